"""Motor outputs in PX4's units: the map from the output parameters, PWM and DShot
decoding, ESC rpm, the SITL's output stage, and the service against a scripted PX4 peer that sends
PWM or DShot values."""

from __future__ import annotations

import math
import struct
import threading
import time
from typing import Any

import pytest

from companion.link.motor_outputs import (
    MotorOutputReader,
    motor_output_map,
    param_number,
    rpm_from_signal,
    signals_from_rpm,
)
from companion.vehicle import load_vehicle
from sitl.autopilot.outputs import esc_rpm, output_values
from sitl.autopilot.params import ParamStore


def _px4_params(**over: float) -> dict[str, float]:
    """What a PX4 with motors 1-4 on PWM_MAIN 1-4 reports (PX4 SITL defaults)."""
    p: dict[str, float] = {}
    for n in range(1, 9):
        p[f"PWM_MAIN_FUNC{n}"] = 100 + n if n <= 4 else 0
        p[f"PWM_MAIN_MIN{n}"], p[f"PWM_MAIN_MAX{n}"], p[f"PWM_MAIN_DIS{n}"] = 1000, 2000, 900
    p["PWM_MAIN_REV"] = 0
    p.update(over)
    return p


def test_pwm_map_inverts_the_mixer_module_to_within_its_rounding() -> None:
    m = motor_output_map(_px4_params(PWM_MAIN_MIN2=1100, PWM_MAIN_MAX2=1900))
    assert not isinstance(m, str) and m.protocol == "pwm"
    store = ParamStore()
    store.set("PWM_MAIN_MIN2", 1100)
    store.set("PWM_MAIN_MAX2", 1900)
    u = [0.0, 0.3337, 0.81, 1.0]
    raw = output_values(u, True, store)
    assert raw[:4] == [1000.0, 1367.0, 1810.0, 2000.0]  # round(MIN + (MAX - MIN) u)
    back = m.signals(raw)
    assert back is not None
    assert max(abs(a - b) for a, b in zip(back, u, strict=True)) <= 0.5 / 800  # half a microsecond of the range
    assert m.signals(output_values(u, False, store)) == [0.0] * 4  # disarmed: PWM_MAIN_DISn, stopped


def test_motors_follow_their_output_function_not_the_channel_number() -> None:
    p = _px4_params(PWM_MAIN_FUNC1=0, PWM_MAIN_FUNC5=101, PWM_MAIN_REV=0b10000)  # motor 1 on output 5, reversed
    m = motor_output_map(p)
    assert not isinstance(m, str) and m.channels == (4, 1, 2, 3)
    raw = [900, 1500, 1500, 1500, 1250, 0, 0, 0]
    assert m.signals(raw) == pytest.approx([0.75, 0.5, 0.5, 0.5])


def test_dshot_map_from_timer_config_and_dshot_min() -> None:
    p = _px4_params(PWM_MAIN_TIM0=-3, PWM_MAIN_TIM1=-3, DSHOT_MIN=0.055)
    m = motor_output_map(p)
    assert not isinstance(m, str) and m.protocol == "dshot"
    lo = int(0.055 * 1999)  # DShot.cpp apply_min_values: 109
    assert m.lo[0] == lo and m.hi[0] == 1999 and m.disarmed[0] == 0
    assert m.signals([0, lo, (lo + 1999) / 2, 1999]) == pytest.approx([0.0, 0.0, 0.5, 1.0])
    assert isinstance(motor_output_map(_px4_params(PWM_MAIN_TIM0=-3)), str)  # DShot min not read
    assert motor_output_map(_px4_params(PWM_MAIN_TIM0=400)).protocol == "pwm"  # type: ignore[union-attr]


@pytest.mark.parametrize("params, words", [
    ({}, "motor 1: no output with PWM_MAIN_FUNCn = 101"),
    (_px4_params(PWM_MAIN_FUNC5=101), "motor 1: 2 output"),
    (_px4_params(PWM_MAIN_TIM0=-3, PWM_MAIN_TIM1=400, DSHOT_MIN=0.05), "mixes DShot and PWM"),
    ({k: v for k, v in _px4_params().items() if k != "PWM_MAIN_MAX3"}, "PWM_MAIN_MIN/MAX/DIS3 not all read"),
    (_px4_params(PWM_MAIN_MIN1=1500, PWM_MAIN_MAX1=1500), "leave no range"),
])
def test_the_map_says_why_it_cannot_tell(params: dict[str, float], words: str) -> None:
    got = motor_output_map(params)
    assert isinstance(got, str) and words in got


def test_values_outside_the_protocol_switch_the_estimator_input_off() -> None:
    rotors = load_vehicle().rotors
    r = MotorOutputReader(rotors)
    for k, v in _px4_params().items():
        assert r.on_param(k, v, 9, bytewise=False)
    assert not r.on_param("MC_ROLL_P", 6.5, 9, bytewise=False)
    assert "PWM outputs" in r.decide()
    assert r.signals([1500.0] * 4 + [900.0] * 4)[0] == pytest.approx([0.5] * 4)
    # 0..1 values read as PWM (a SITL with SIM_ACT_NORM = 1 and --motor-outputs auto)
    u, note = r.signals([0.5] * 4 + [0.0] * 4)
    assert u is None and note is not None and "are not PWM commands" in note
    assert r.signals([1500.0] * 8) == (None, None) and r.implausible == 1  # off for good, said once


def test_int32_parameters_decode_bytewise_from_px4_and_cast_from_ardupilot() -> None:
    wire = struct.unpack("<f", struct.pack("<i", 101))[0]
    assert param_number(wire, 6, bytewise=True) == 101.0
    assert param_number(101.0, 6, bytewise=False) == 101.0
    assert param_number(0.055, 9, bytewise=True) == pytest.approx(0.055)


def test_esc_rpm_round_trips_to_the_lagged_command() -> None:
    rotors = load_vehicle().rotors
    u = [0.0, 0.2, 0.55, 1.0]
    rpm = [rpm_from_signal(x, rotors, 9000.0) for x in u]
    assert rpm[3] == pytest.approx(9000.0) and rpm[1] == pytest.approx(9000.0 * math.sqrt(0.2))
    back = signals_from_rpm([round(x) for x in rpm], rotors, 9000.0)
    assert back is not None and max(abs(a - b) for a, b in zip(back, u, strict=True)) < 2e-4  # 1 rpm of 9000
    assert signals_from_rpm([math.nan, 0, 0, 0], rotors, 9000.0) is None
    with pytest.raises(ValueError, match="max_rpm"):
        esc_rpm(u, rotors, True)


def test_sitl_sends_normalized_outputs_behind_sim_act_norm() -> None:
    store = ParamStore()
    assert output_values([0.5] * 4, True, store)[:4] == [1500.0] * 4
    store.set("SIM_ACT_NORM", 1)
    assert output_values([0.5] * 4, True, store)[:4] == [0.5] * 4


# -- the service against a scripted PX4 peer -----------------------------------------------------

def _px4_peer(port_companion: int, port_self: int, stop: threading.Event, params: dict[str, float],
              raw_at_half: list[float]) -> None:
    """HEARTBEAT as PX4 (autopilot 12), INT32 parameters byte-wise, ODOMETRY, HIGHRES_IMU and
    ACTUATOR_OUTPUT_STATUS with every motor at half command in the peer's units."""
    from sitl.mavlink_io import UdpLink, mavlink

    link = UdpLink("fake_px4", ("127.0.0.1", port_self), ("127.0.0.1", port_companion), 1, 1)
    t_us = 0

    def handle(m: Any) -> None:
        if m.get_type() == "PARAM_REQUEST_READ":
            name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode()
            if name in params:
                v = params[name]
                is_int = name != "DSHOT_MIN"
                wire = struct.unpack("<f", struct.pack("<i", int(v)))[0] if is_int else v
                link.mav.param_value_send(name.encode(), wire, 6 if is_int else 9, len(params), 0)
            elif name == "MAV_FWDEXTSP":
                link.mav.param_value_send(b"MAV_FWDEXTSP", struct.unpack("<f", struct.pack("<i", 1))[0], 6, 1, 0)
        elif m.get_type() == "COMMAND_LONG":  # answered, as PX4 answers every command
            link.mav.command_ack_send(m.command, mavlink.MAV_RESULT_ACCEPTED)

    try:
        while not stop.is_set():
            link.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 1, 0, 3)
            for _ in range(25):
                link.mav.odometry_send(t_us, 1, 12, 0.0, 0.0, 0.0, [1, 0, 0, 0], 0, 0, 0, 0, 0, 0,
                                       [math.nan] * 21, [math.nan] * 21)
                link.mav.highres_imu_send(t_us, 0.0, 0.0, -9.81, 0, 0, 0, 0, 0, 0, 1013.0, 0, 0, 20.0, 0)
                link.mav.actuator_output_status_send(t_us, 8, raw_at_half + [0.0] * (32 - len(raw_at_half)))
                t_us += 4000
                link.poll(handle)
                time.sleep(0.004)
    finally:
        link.close()


@pytest.mark.parametrize("protocol", ["pwm", "dshot"])
def test_service_reads_px4_pwm_and_dshot_outputs_as_commands(protocol: str) -> None:
    from mavclient import free_udp_ports

    from companion.control.gains import CONTROLLERS_DIR
    from companion.mission import MISSIONS_DIR, load_mission
    from companion.service import CompanionService, ServiceConfig

    if protocol == "pwm":
        params, raw = _px4_params(), [1500.0] * 4 + [900.0] * 4
    else:
        params = _px4_params(PWM_MAIN_TIM0=-3, PWM_MAIN_TIM1=-3, DSHOT_MIN=0.055)
        raw = [(109 + 1999) / 2] * 4 + [0.0] * 4
    p_comp, p_ap = free_udp_ports(2)
    stop = threading.Event()
    th = threading.Thread(target=_px4_peer, args=(p_comp, p_ap, stop, params, raw), daemon=True)
    th.start()
    try:
        cfg = ServiceConfig(connect=f"udpin:127.0.0.1:{p_comp}", timeout_s=4.0, arm=False)
        res = CompanionService(cfg, load_vehicle(), CONTROLLERS_DIR / "rates/ftc_thrust_axis_eso.toml",
                               load_mission(MISSIONS_DIR / "helix.toml")).run()
    finally:
        stop.set()
        th.join(timeout=5)
    mo = res.summary["motor_outputs"]
    assert mo["map"] is not None and mo["map"].startswith(protocol.upper()), mo
    assert mo["samples"] > 0 and mo["implausible"] == 0
    assert mo["last_signals"] == pytest.approx([0.5] * 4, abs=1e-3)


def test_sitl_esc_status_reports_the_rotor_speeds_only_with_max_rpm(tmp_path: Any) -> None:
    from mavclient import RunningBridge, mavlink
    from test_bridge import stream

    from companion.link.dialect import ESC_STATUS_ID
    from companion.vehicle import DEFAULT_VEHICLE

    with RunningBridge(lockstep=False) as rb, rb.client() as c:
        assert c.command(mavlink.MAV_CMD_REQUEST_MESSAGE, ESC_STATUS_ID).result == mavlink.MAV_RESULT_FAILED
        rb.stop()
    text = DEFAULT_VEHICLE.read_text().replace("thr_mdl_fac = 0.0", "thr_mdl_fac = 0.0\nmax_rpm = 9000.0", 1)
    vfile = tmp_path / "vehicle_rpm.toml"
    vfile.write_text(text)
    with RunningBridge(lockstep=False, vehicle=vfile) as rb, rb.client() as c:
        c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS, 20000)
        c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, ESC_STATUS_ID, 20000)
        stream(c, 0.3, 0.0)
        assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 29, 6, 0).result == mavlink.MAV_RESULT_ACCEPTED
        assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0).result == mavlink.MAV_RESULT_ACCEPTED
        stream(c, 1.0, 0.5)  # 1 s at a constant collective: the motors have settled (tau 30 ms)
        out, esc = c.wait_type("ACTUATOR_OUTPUT_STATUS"), c.wait_type("ESC_STATUS")
        rb.stop()
    assert out is not None and esc is not None and esc.index == 0
    rotors = load_vehicle(vfile).rotors
    for pwm, rpm in zip(out.actuator[:4], esc.rpm, strict=True):
        # the same motor seen twice: its command in microseconds, its speed in rpm (within 1 %)
        assert rpm == pytest.approx(rpm_from_signal((pwm - 1000.0) / 1000.0, rotors, 9000.0), rel=0.01)
