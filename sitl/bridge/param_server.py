"""The SITL's side of the MAVLink parameter protocol, as PX4 answers it (docs/design/mavlink.md 5):
PARAM_REQUEST_LIST (paced: a few values per frame), PARAM_REQUEST_READ by name or index (an unknown
name gets no PARAM_VALUE, a STATUSTEXT instead), PARAM_SET (the new value, or the unchanged one when
refused, echoed to every link), INT32 byte-wise in the float field (5.3).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Sequence
from typing import Any

from sitl.autopilot.params import INT32, ParamError, ParamStore
from sitl.mavlink_io import mavlink

PARAMS_PER_FRAME = 25


def param_name(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode(errors="replace")
    return str(raw).split("\x00", 1)[0]


def decode_int32(wire: float) -> int:
    """INT32 in PARAM_SET: PX4 clients send it byte-wise (the int's bytes in the float); some send
    the plain float value. A whole-number float that is not a denormal is taken as the value."""
    if math.isfinite(wire) and wire == int(wire) and (wire == 0.0 or abs(wire) >= 1e-30):
        return int(wire)
    return struct.unpack("<i", struct.pack("<f", wire))[0]


class ParamServer:
    def __init__(self, params: ParamStore, links: Sequence[Any], statustext: Callable[[int, str], None],
                 on_change: Callable[[str], None], bytewise: bool = True) -> None:
        """``bytewise``: INT32 values travel as the int's bytes in the float field (PX4); ArduPilot
        sends every value as the float it casts to (``AP_Param::cast_to_float``)."""
        self.params, self.links, self.statustext, self.on_change = params, links, statustext, on_change
        self.bytewise = bytewise
        self.queue: dict[str, list[int]] = {lk.name: [] for lk in links}

    def value_message(self, name: str) -> Any:
        v = self.params.get(name)
        ptype = self.params.type_of(name)
        bytewise = self.bytewise and ptype == INT32
        wire = struct.unpack("<f", struct.pack("<i", int(v)))[0] if bytewise else v
        return mavlink.MAVLink_param_value_message(name.encode(), wire, ptype, len(self.params),
                                                   self.params.index(name))

    def send_queued(self) -> None:
        """The frame's share of each link's PARAM_REQUEST_LIST answer."""
        for link in self.links:
            q = self.queue[link.name]
            for _ in range(min(len(q), PARAMS_PER_FRAME)):
                link.send(self.value_message(self.params.names[q.pop(0)]))

    def on_request_list(self, link: Any) -> None:
        self.queue[link.name] = list(range(len(self.params)))

    def on_read(self, link: Any, m: Any) -> None:
        name = param_name(m.param_id)
        if m.param_index >= 0:
            if m.param_index < len(self.params):
                link.send(self.value_message(self.params.names[m.param_index]))
            return
        if name in self.params.defs:
            link.send(self.value_message(name))
        else:
            self.statustext(4, f"Unknown parameter {name}")

    def on_set(self, m: Any) -> None:
        name = param_name(m.param_id)
        if name not in self.params.defs:
            self.statustext(4, f"Param set refused: unknown parameter {name}")
            return  # no value to echo for a name we do not have
        value = float(m.param_value)
        if self.params.type_of(name) == INT32 and self.bytewise:
            value = float(decode_int32(m.param_value))
        try:
            self.params.set(name, value)
            self.on_change(name)
        except ParamError as exc:
            self.statustext(4, f"Param set refused: {exc}"[:50])
        msg = self.value_message(name)
        for lk in self.links:  # echoed to every link, also when refused (unchanged value)
            lk.send(msg)
