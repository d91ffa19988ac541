"""``companion params push|diff``: parameter files against a live autopilot (a shell).

Files: QGroundControl ``.params`` (TAB separated: vehicle, component, name, value, MAV_PARAM_TYPE)
or ArduPilot / MAVProxy ``.parm`` (``NAME VALUE`` or ``NAME,VALUE``, ``#`` comments). ``push`` sets
each parameter with PARAM_SET and verifies the PARAM_VALUE echo; ``diff`` downloads the whole set
(PARAM_REQUEST_LIST) and prints what differs. INT32 values travel byte-wise for PX4 (the int's
bytes in the float field, as PX4 sends them) and as plain floats for ArduPilot (C-cast).
"""

from __future__ import annotations

import math
import os
import struct
import time
from pathlib import Path
from typing import Any

from companion.link.param_client import ParamClient
from companion.param_files import ParamFileError, read_param_file

os.environ.setdefault("MAVLINK20", "1")

INT_TYPES = {1, 2, 3, 4, 5, 6}  # MAV_PARAM_TYPE_*INT8..INT32


def _encode(value: float, ptype: int, bytewise: bool) -> float:
    if ptype in INT_TYPES and bytewise:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return value


def _decode(wire: float, ptype: int, bytewise: bool) -> float:
    if ptype in INT_TYPES and bytewise:
        return float(struct.unpack("<i", struct.pack("<f", wire))[0])
    return wire


def _same(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-6)


def _connect(url: str, timeout: float, baud: int = 921600) -> tuple[Any, bool]:
    from pymavlink import mavutil

    # baud: for a serial device (pymavlink's own default, 115200, is not what a companion UART runs)
    conn = mavutil.mavlink_connection(url, source_system=255, source_component=190, baud=baud)
    hb = conn.wait_heartbeat(timeout=timeout)
    if hb is None:
        conn.close()
        raise ParamFileError(f"no autopilot heartbeat on {url} within {timeout:g} s")
    return conn, hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4


def _client(conn: Any) -> ParamClient:
    """The parameter protocol with its retries (companion/link/param_client.py) on a connection."""
    return ParamClient(
        lambda name: conn.mav.param_request_read_send(conn.target_system, conn.target_component, name.encode(), -1),
        lambda name, wire, ptype: conn.mav.param_set_send(conn.target_system, conn.target_component,
                                                          name.encode(), wire, ptype))


def _run(conn: Any, client: ParamClient, timeout: float) -> None:
    """Feed PARAM_VALUEs to the client until it has nothing in flight, or ``timeout`` [s]."""
    deadline = time.monotonic() + timeout
    while not client.idle and time.monotonic() < deadline:
        m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.05)
        if m is not None:
            client.on_value(m.param_id, m.param_value, m.param_type)
        client.poll(time.monotonic())


def set_param(conn: Any, name: str, value: float, ptype: int, bytewise: bool, timeout: float) -> float | None:
    """PARAM_SET one parameter, resent until its PARAM_VALUE echo (3 retries); returns the value the
    autopilot kept (decoded; ``bytewise``: PX4's byte-wise INT32 encoding), or None without an echo."""
    client = _client(conn)
    work = client.set(name, _encode(value, ptype, bytewise), ptype, time.monotonic())
    _run(conn, client, timeout)
    if work.value is None or work.param_type is None:
        return None
    return _decode(work.value, work.param_type, bytewise)


SITL_UID = 0x5349544C  # "SITL": the bundled SITL's AUTOPILOT_VERSION uid (sitl/bridge/telemetry.py)
FAILURE_INJECTION_PARAMS = ("SYS_FAILURE_EN",)  # PX4: lets anyone on the link stop a motor (MAV_CMD_INJECT_FAILURE)


def is_bundled_sitl(conn: Any, timeout: float = 2.0) -> bool:
    """Whether the autopilot is this project's SITL: its AUTOPILOT_VERSION (MAV_CMD_REQUEST_MESSAGE 148)
    carries the uid "SITL". No answer, or any other uid, is a vehicle as far as safety goes."""
    conn.mav.command_long_send(conn.target_system, conn.target_component, 512, 0, 148, 0, 0, 0, 0, 0, 0)
    m = conn.recv_match(type="AUTOPILOT_VERSION", blocking=True, timeout=timeout)
    return m is not None and m.uid == SITL_UID


def push(path: str | Path, url: str, timeout: float = 3.0, baud: int = 921600,
         allow_failure_injection: bool = False) -> tuple[list[str], list[str]]:
    """Set every parameter of the file; returns (confirmed, problems). A file that enables failure
    injection (SYS_FAILURE_EN != 0) is refused for that parameter on anything but the bundled SITL,
    unless ``allow_failure_injection`` (with it on, anyone on the link can stop a motor)."""
    entries = read_param_file(path)
    conn, bytewise = _connect(url, 10.0, baud)
    ok, bad = [], []
    try:
        enabling = [e for e in entries if e.name in FAILURE_INJECTION_PARAMS and e.value != 0]
        refuse = bool(enabling) and not allow_failure_injection and not is_bundled_sitl(conn)
        for e in entries:
            if refuse and e in enabling:
                bad.append(f"{e.name}: not set: it enables failure injection (anyone on the link could stop a "
                           "motor) and the autopilot is not the bundled SITL; --allow-failure-injection to set it")
                continue
            ptype = e.ptype if e.ptype is not None else 9
            value = set_param(conn, e.name, e.value, ptype, bytewise, timeout)
            if value is None:
                bad.append(f"{e.name}: no echo within {timeout:g} s (unknown to the autopilot?)")
                continue
            if _same(value, e.value):
                ok.append(e.name)
            else:
                bad.append(f"{e.name}: asked {e.value:g}, the autopilot kept {value:g}")
    finally:
        conn.close()
    return ok, bad


def diff(path: str | Path, url: str, timeout: float = 20.0, baud: int = 921600) -> list[str]:
    """Download all parameters and list the file's entries that differ (or are missing)."""
    entries = read_param_file(path)
    conn, bytewise = _connect(url, 10.0, baud)
    values: dict[str, float] = {}
    try:
        conn.mav.param_request_list_send(conn.target_system, conn.target_component)
        deadline = time.monotonic() + timeout
        count = None
        while (rest := deadline - time.monotonic()) > 0 and (count is None or len(values) < count):
            m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=min(rest, 2.0))
            if m is None:
                break
            count = m.param_count
            values[m.param_id] = _decode(m.param_value, m.param_type, bytewise)
        # what the list did not bring (a lost PARAM_VALUE): asked for by name, with retries
        missing = [e.name for e in entries if e.name not in values]
        if missing:
            client = _client(conn)
            works = [client.read(name, time.monotonic()) for name in missing]
            _run(conn, client, 5.0)
            for w in works:
                if w.value is not None and w.param_type is not None:
                    values[w.name] = _decode(w.value, w.param_type, bytewise)
    finally:
        conn.close()
    out = []
    for e in entries:
        if e.name not in values:
            out.append(f"{e.name}: not on the autopilot (file {e.value:g})")
        elif not _same(values[e.name], e.value):
            out.append(f"{e.name}: autopilot {values[e.name]:g}, file {e.value:g}")
    return out
