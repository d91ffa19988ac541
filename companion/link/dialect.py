"""ESC_STATUS (291) for pymavlink's dialects, which lack it (docs/design/mavlink.md, "the fork has 207
messages ... ESC_STATUS is missing"). The one message is added to a dialect module's ``mavlink_map``
so that its parser decodes it and its ``MAVLink`` object can pack it; framing, CRC and signing stay
pymavlink's.

Definition (mavlink/mavlink ``common.xml``): index uint8, time_usec uint64 [us], rpm int32[4],
voltage float[4] [V], current float[4] [A]; CRC extra 10, payload 57 bytes. On the wire the fields are
sorted by type size: time_usec, rpm, voltage, current, index.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from types import ModuleType
from typing import Any, ClassVar

ESC_STATUS_ID = 291
ESC_STATUS_CRC_EXTRA = 10


def register_esc_status(dialect: ModuleType) -> Any:
    """Add ESC_STATUS to ``dialect`` (a pymavlink dialect module) once; returns its message class."""
    have = dialect.mavlink_map.get(ESC_STATUS_ID)
    if have is not None:
        return have
    base = dialect.MAVLink_message

    class EscStatusMessage(base):  # type: ignore[misc, valid-type]
        """ESC_STATUS: measured rpm, voltage and current of 4 ESCs from ``index``."""

        id = ESC_STATUS_ID
        msgname = "ESC_STATUS"
        fieldnames: ClassVar[list[str]] = ["index", "time_usec", "rpm", "voltage", "current"]
        ordered_fieldnames: ClassVar[list[str]] = ["time_usec", "rpm", "voltage", "current", "index"]
        fieldtypes: ClassVar[list[str]] = ["uint8_t", "uint64_t", "int32_t", "float", "float"]
        fielddisplays_by_name: ClassVar[dict[str, str]] = {}
        fieldenums_by_name: ClassVar[dict[str, str]] = {}
        fieldunits_by_name: ClassVar[dict[str, str]] = {"time_usec": "us", "rpm": "rpm", "voltage": "V", "current": "A"}
        native_format = bytearray(b"<QiffB")
        orders: ClassVar[list[int]] = [4, 0, 1, 2, 3]
        lengths: ClassVar[list[int]] = [1, 4, 4, 4, 1]
        array_lengths: ClassVar[list[int]] = [0, 4, 4, 4, 0]
        crc_extra = ESC_STATUS_CRC_EXTRA
        unpacker = struct.Struct("<Q4i4f4fB")
        instance_field = "index"
        instance_offset = 56

        def __init__(self, index: int, time_usec: int, rpm: Sequence[int], voltage: Sequence[float],
                     current: Sequence[float]) -> None:
            base.__init__(self, ESC_STATUS_ID, "ESC_STATUS")
            self._fieldnames = EscStatusMessage.fieldnames
            self._instance_field = EscStatusMessage.instance_field
            self._instance_offset = EscStatusMessage.instance_offset
            self.index, self.time_usec = index, time_usec
            self.rpm, self.voltage, self.current = list(rpm), list(voltage), list(current)

        def pack(self, mav: Any, force_mavlink1: bool = False) -> bytes:
            payload = self.unpacker.pack(self.time_usec, *self.rpm[:4], *self.voltage[:4], *self.current[:4],
                                         self.index)
            return bytes(self._pack(mav, self.crc_extra, payload, force_mavlink1=force_mavlink1))

    dialect.mavlink_map[ESC_STATUS_ID] = EscStatusMessage
    setattr(dialect, "MAVLINK_MSG_ID_ESC_STATUS", ESC_STATUS_ID)  # noqa: B010 (a module, typed without them)
    setattr(dialect, "MAVLink_esc_status_message", EscStatusMessage)  # noqa: B010
    return EscStatusMessage
