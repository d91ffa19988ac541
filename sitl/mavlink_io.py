"""MAVLink endpoints over UDP with pymavlink doing framing, CRC and signing (a shell module).

:class:`UdpLink` binds a local port and sends to a fixed remote (PX4 SITL style: the offboard-API
link sends to 14540 from 14580, the ground-station link to 14550 from 18570). Every datagram is
parsed on its own (the parser is reset between datagrams, so a truncated packet cannot swallow
the next one). Malformed input (bad CRC, truncation, unknown ids, random bytes) is counted and
dropped; with a signing key, unsigned or wrongly signed packets are rejected and counted.
Optionally every packet, both ways, goes to a .tlog (8-byte big-endian microseconds + frame).
"""

from __future__ import annotations

import os
import socket
import struct
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink

from companion.link.dialect import register_esc_status
from companion.link.signing import signing_timestamp_now

ESC_STATUS = register_esc_status(mavlink)  # pymavlink's dialect lacks it

ALWAYS_UNSIGNED_OK = {mavlink.MAVLINK_MSG_ID_RADIO_STATUS}


class TlogWriter:
    """``>Q`` microseconds since the epoch, then the raw frame (what mavlogdump and MAVExplorer read)."""

    def __init__(self, path: str | Path, clock: Callable[[], float] = time.time) -> None:
        """``clock``: unix time [s] of a record (the bridge in lockstep: its start plus sim time)."""
        self.fh: BinaryIO = Path(path).open("wb")  # noqa: SIM115 (closed by close(), lives with the bridge)
        self.clock = clock

    def write(self, frame: bytes) -> None:
        self.fh.write(struct.pack(">Q", int(self.clock() * 1e6)) + frame)

    def close(self) -> None:
        self.fh.close()


class UdpLink:
    def __init__(self, name: str, bind: tuple[str, int], remote: tuple[str, int], sysid: int, compid: int,
                 signing_key: bytes | None = None, tlog: TlogWriter | None = None,
                 reply_to_sender: bool = False) -> None:
        self.name = name
        self.remote = remote
        self.reply_to_sender = reply_to_sender
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        # bursts (a parameter download, a flood) must not overflow the kernel buffer between frames
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 * 1024 * 1024)
        self.sock.bind(bind)
        self.sock.setblocking(False)
        self.local = self.sock.getsockname()
        self.tlog = tlog
        self.mav = mavlink.MAVLink(self, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self.packets_in = 0
        self.packets_out = 0
        self.malformed = 0
        self.rejected_signing = 0
        self.send_errors = 0
        self.signing = signing_key is not None
        if signing_key is not None:
            s = self.mav.signing
            s.secret_key = signing_key
            s.sign_outgoing = True
            s.link_id = 0
            s.timestamp = signing_timestamp_now()
            s.allow_unsigned_callback = self._allow_unsigned

    @staticmethod
    def _allow_unsigned(mav: Any, msg_id: int) -> bool:
        return msg_id in ALWAYS_UNSIGNED_OK

    # the MAVLink object writes through us
    def write(self, buf: bytes) -> None:
        try:
            self.sock.sendto(bytes(buf), self.remote)
            self.packets_out += 1
        except OSError:
            self.send_errors += 1  # nobody listening yet (ICMP refusal) is not an error of ours
        if self.tlog is not None:
            self.tlog.write(bytes(buf))

    def send(self, msg: Any) -> None:
        self.mav.send(msg)

    def _reset_parser(self) -> int:
        mav = self.mav
        left = len(mav.buf) - mav.buf_index
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavlink.HEADER_LEN_V1 + 2
        mav.have_prefix_error = False
        return left

    def poll(self, handle: Callable[[Any], None]) -> int:
        """Read every pending datagram; call ``handle`` for each good message. Returns the count."""
        n = 0
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return n
            except OSError:
                return n
            if self.reply_to_sender:
                self.remote = addr
            if self.tlog is not None:
                self.tlog.write(data)
            rej_before = self.mav.signing.reject_count
            try:
                msgs = self.mav.parse_buffer(data) or []
            except Exception:
                self.malformed += 1
                self._reset_parser()
                continue
            if self._reset_parser() > 0:
                self.malformed += 1  # truncated: the rest of a packet never came
            rejected = self.mav.signing.reject_count - rej_before
            self.rejected_signing += rejected
            for m in msgs:
                if isinstance(m, mavlink.MAVLink_unknown):
                    self.malformed += 1  # a message id this dialect does not know
                    continue
                if m.get_type() == "BAD_DATA":
                    if rejected > 0:
                        rejected -= 1  # counted as a signing rejection already
                    else:
                        self.malformed += 1
                    continue
                self.packets_in += 1
                n += 1
                handle(m)

    def fileno(self) -> int:
        return self.sock.fileno()

    def close(self) -> None:
        self.sock.close()

    def stats(self) -> dict[str, Any]:
        return {"local": f"{self.local[0]}:{self.local[1]}", "remote": f"{self.remote[0]}:{self.remote[1]}",
                "packets_in": self.packets_in, "packets_out": self.packets_out, "malformed_dropped": self.malformed,
                "rejected_signing": self.rejected_signing, "signing": self.signing}
