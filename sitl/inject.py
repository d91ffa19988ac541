"""``sitl inject``: fault injection into a running vehicle over its ground-station link.

Our SITL: PARAM_SET of ``SIM_MOTn_EFF`` / ``SIM_MOTn_BIAS`` (and ``SIM_FAULT_T`` for ``--at``),
confirmed by the PARAM_VALUE echo carrying the value we asked for. ``--standard``: only the
standard ``MAV_CMD_INJECT_FAILURE`` (unit 101 motor), confirmed by COMMAND_ACK, so the same command
works against PX4 SITL (with ``SYS_FAILURE_EN = 1`` there too). Exit codes: 0 confirmed, 1 no vehicle
or timeout, 2 refused or denied.
"""

from __future__ import annotations

import math
import os
import struct
import sys
import time
from typing import Any

os.environ.setdefault("MAVLINK20", "1")


class InjectError(Exception):
    def __init__(self, code: int, text: str) -> None:
        super().__init__(text)
        self.code = code


def connect_ground_station(url: str, timeout: float) -> Any:
    """A pymavlink connection as a ground station (255/190) once a vehicle heartbeat arrives."""
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(url, source_system=255, source_component=190)
    hb = conn.wait_heartbeat(timeout=timeout)
    if hb is None:
        conn.close()
        raise InjectError(1, f"no vehicle heartbeat on {url} within {timeout:g} s")
    return conn


def set_sim_param(conn: Any, name: str, value: float, timeout: float) -> float:
    """PARAM_SET of a REAL32 SIM_* parameter, confirmed by its PARAM_VALUE echo (InjectError otherwise)."""
    conn.mav.param_set_send(conn.target_system, conn.target_component, name.encode(), value,
                            9)  # the SIM_* parameters are REAL32
    deadline = time.monotonic() + timeout
    while (rest := deadline - time.monotonic()) > 0:
        m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=rest)
        if m is None:
            break
        if m.param_id == name:
            if abs(m.param_value - struct.unpack("<f", struct.pack("<f", value))[0]) > 1e-6:
                raise InjectError(2, f"vehicle refused {name} = {value:g} (kept {m.param_value:g})")
            return float(m.param_value)
    raise InjectError(1, f"no PARAM_VALUE echo for {name} within {timeout:g} s")


def _standard(conn: Any, motor: int, failure_type: int, timeout: float) -> None:
    from pymavlink import mavutil

    conn.mav.command_long_send(conn.target_system, conn.target_component, mavutil.mavlink.MAV_CMD_INJECT_FAILURE, 0,
                               mavutil.mavlink.FAILURE_UNIT_SYSTEM_MOTOR, failure_type, motor, math.nan, 0, 0, 0)
    deadline = time.monotonic() + timeout
    while (rest := deadline - time.monotonic()) > 0:
        m = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=rest)
        if m is None:
            break
        if m.command == mavutil.mavlink.MAV_CMD_INJECT_FAILURE:
            if m.result == mavutil.mavlink.MAV_RESULT_ACCEPTED:
                return
            names = {1: "temporarily rejected", 2: "denied (is SYS_FAILURE_EN = 1?)", 3: "unsupported", 4: "failed"}
            raise InjectError(2, f"MAV_CMD_INJECT_FAILURE {names.get(m.result, m.result)}")
    raise InjectError(1, f"no COMMAND_ACK within {timeout:g} s")


def run_inject(args: Any) -> int:
    try:
        if not 1 <= args.motor <= 4 and not (args.clear and args.motor == 0):
            raise InjectError(2, f"unknown motor {args.motor}: a quad-X has motors 1..4")
        conn = connect_ground_station(args.connect, args.timeout)
        try:
            if args.standard:
                from pymavlink import mavutil

                ftype = (mavutil.mavlink.FAILURE_TYPE_OK if args.clear else
                         mavutil.mavlink.FAILURE_TYPE_OFF if args.off else
                         {"slow": mavutil.mavlink.FAILURE_TYPE_SLOW, "stuck": mavutil.mavlink.FAILURE_TYPE_STUCK,
                          "intermittent": mavutil.mavlink.FAILURE_TYPE_INTERMITTENT}[args.type])
                _standard(conn, args.motor, ftype, args.timeout)
                print(f"MAV_CMD_INJECT_FAILURE motor {args.motor} type {ftype}: accepted")
                return 0
            motors = [args.motor] if args.motor else [1, 2, 3, 4]
            if args.at is not None:
                set_sim_param(conn, "SIM_FAULT_T", args.at, args.timeout)
            for mot in motors:
                if args.clear:
                    eff, bias = 1.0, 0.0
                elif args.off:
                    eff, bias = 0.0, 0.0
                else:
                    if args.effectiveness is None and args.bias is None:
                        raise InjectError(2, "say --effectiveness F, --bias N, --off or --clear")
                    eff = 1.0 if args.effectiveness is None else args.effectiveness
                    bias = 0.0 if args.bias is None else args.bias
                    if not 0.0 <= eff <= 1.0:
                        raise InjectError(2, f"effectiveness must be in [0, 1], got {eff}")
                set_sim_param(conn, f"SIM_MOT{mot}_BIAS", bias, args.timeout)
                set_sim_param(conn, f"SIM_MOT{mot}_EFF", eff, args.timeout)
                print(f"motor {mot}: effectiveness {eff:g}, bias {bias:g} N"
                      + (f" from t = {args.at:g} s" if args.at is not None else "") + ": confirmed")
            return 0
        finally:
            conn.close()
    except InjectError as exc:
        print(f"sitl inject: {exc}", file=sys.stderr)
        return exc.code
