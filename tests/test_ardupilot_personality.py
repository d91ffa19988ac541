"""The SITL's ArduPilot personality: what it is toward a peer (HEARTBEAT, modes, streams,
parameters, arming, GUID_TIMEOUT), and the companion's ArduPilot profile flying it over MAVLink."""

from __future__ import annotations

import math
import struct
import time
from typing import Any

import pytest
from mavclient import RunningBridge

from companion.link.stream_manager import ESTIMATOR_STREAMS, POSE_STREAMS, RAW_IMU_ID, UNUSED_STREAMS
from companion.rotation import quat_to_euler
from companion.vehicle import FIRMWARE_PARAMS, VehicleModel, load_vehicle
from sitl.autopilot.ardupilot_params import load_parm
from sitl.autopilot.core import Setpoint
from sitl.autopilot.params import ParamError
from sitl.bridge.personality import ardupilot
from sitl.bridge.telemetry import ID_TO_NAME
from sitl.mavlink_io import mavlink
from sitl.plant.jsbsim_engine import make_plant

AP = FIRMWARE_PARAMS / "ardupilot"
AP_FILES = [AP / "companion_guided.parm", AP / "sitl_no_rc.parm"]
# the watchdog at 400 ms: bridge and service share this process (one GIL), and under the full
# suite a 100 ms pause of either thread fires the real default (as tests/test_end_to_end.py)
STALE_S = 0.4


def _ack(c, command: int):
    return c.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == command)


def test_heartbeat_modes_and_arming_as_arducopter() -> None:
    with RunningBridge(autopilot="ardupilot", lockstep=False, params=AP_FILES) as rb, rb.client("gcs") as c:
        hb = c.wait(lambda m: m.get_type() == "HEARTBEAT")
        assert hb.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.custom_mode == 0  # STABILIZE
        c.mav.command_long_send(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 9, 0, 0, 0, 0, 0)  # LAND
        assert _ack(c, mavlink.MAV_CMD_DO_SET_MODE).result == mavlink.MAV_RESULT_ACCEPTED
        c.mav.command_long_send(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        assert _ack(c, mavlink.MAV_CMD_COMPONENT_ARM_DISARM).result == mavlink.MAV_RESULT_DENIED  # LAND: not armable
        c.mav.command_long_send(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 20, 0, 0, 0, 0, 0)  # GUIDED_NOGPS
        assert _ack(c, mavlink.MAV_CMD_DO_SET_MODE).result == mavlink.MAV_RESULT_ACCEPTED
        c.mav.command_long_send(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 3, 0, 0, 0, 0, 0)  # AUTO: not built
        assert _ack(c, mavlink.MAV_CMD_DO_SET_MODE).result == mavlink.MAV_RESULT_DENIED
        c.mav.command_long_send(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        assert _ack(c, mavlink.MAV_CMD_COMPONENT_ARM_DISARM).result == mavlink.MAV_RESULT_ACCEPTED
        hb = c.wait(lambda m: m.get_type() == "HEARTBEAT" and m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        assert hb.custom_mode == 20 and hb.base_mode & mavlink.MAV_MODE_FLAG_GUIDED_ENABLED


def test_prearm_fails_without_rc_unless_the_throttle_failsafe_is_off() -> None:
    with RunningBridge(autopilot="ardupilot", lockstep=False, params=[AP / "companion_guided.parm"]) as rb, \
            rb.client("gcs") as c:
        c.mav.command_long_send(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        assert _ack(c, mavlink.MAV_CMD_COMPONENT_ARM_DISARM).result == mavlink.MAV_RESULT_DENIED
        assert c.wait(lambda m: m.get_type() == "STATUSTEXT" and "RC not found" in m.text) is not None


@pytest.mark.parametrize("version", ["4.6", "4.5"])
def test_streams_are_only_what_arducopter_has_and_intervals_are_capped(version: str) -> None:
    with RunningBridge(autopilot="ardupilot", ardupilot_version=version, lockstep=False, params=AP_FILES) as rb, \
            rb.client("offboard") as c:
        for mid, want in ((mavlink.MAVLINK_MSG_ID_ODOMETRY, mavlink.MAV_RESULT_DENIED),
                          (mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS, mavlink.MAV_RESULT_DENIED),
                          (mavlink.MAVLINK_MSG_ID_HIGHRES_IMU,
                           mavlink.MAV_RESULT_ACCEPTED if version == "4.6" else mavlink.MAV_RESULT_DENIED),
                          (mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, mavlink.MAV_RESULT_ACCEPTED)):
            c.mav.command_long_send(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mid, 1000, 0, 0, 0, 0, 0)
            assert _ack(c, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL).result == want, mid
        # 1000 us asked, 0.8 x SCHED_LOOP_RATE (400 Hz) given
        assert rb.bridge.streams.rates["offboard"]["SERVO_OUTPUT_RAW"] == pytest.approx(320.0)
        c.mav.command_long_send(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                0, 0, 0, 0, 0, 0)
        av = c.wait(lambda m: m.get_type() == "AUTOPILOT_VERSION")
        assert (av.flight_sw_version >> 16) & 0xFF == int(version.split(".")[1])


def test_every_stream_the_ardupilot_profile_asks_for_is_one_the_personality_sends() -> None:
    asked = {name for name, _ in (*POSE_STREAMS["ardupilot"], *ESTIMATOR_STREAMS["ardupilot"],
                                  *UNUSED_STREAMS["ardupilot"])} | {ID_TO_NAME[RAW_IMU_ID]}
    assert asked <= set(ardupilot("4.6").streams)
    assert "HIGHRES_IMU" not in ardupilot("4.5").streams and "RAW_IMU" in ardupilot("4.5").streams


def test_parameters_travel_cast_to_float_and_a_parm_file_loads_in_either_format(tmp_path) -> None:
    f = tmp_path / "mp.parm"
    f.write_text("# Mission Planner\nGUID_OPTIONS,8\nGUID_TIMEOUT,1.5\n")
    store = ardupilot().make_params(load_vehicle(), [f])
    assert store.get("GUID_OPTIONS") == 8 and store.get("GUID_TIMEOUT") == pytest.approx(1.5)
    bad = tmp_path / "bad.parm"
    bad.write_text("GUID_OPTIONS 8\nNO_SUCH_PARAM 1\n")
    with pytest.raises(ParamError, match=r"bad.parm:2: NO_SUCH_PARAM: unknown parameter"):
        load_parm(store, bad)
    with RunningBridge(autopilot="ardupilot", lockstep=False, params=AP_FILES) as rb, rb.client("gcs") as c:
        c.mav.param_request_read_send(1, 1, b"GUID_OPTIONS", -1)
        pv = c.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "GUID_OPTIONS")
        assert pv.param_value == 8.0  # the value itself, not its int32 bytes
        assert struct.unpack("<i", struct.pack("<f", pv.param_value))[0] != 8


def _guided_nogps_at_5_m(vehicle: VehicleModel) -> tuple[Any, Any, Any, Any]:
    """The ArduCopter-like core flying at 5 m in GUIDED_NOGPS with the companion's parameter files,
    over a plant without ground: (core, plant, state, params)."""
    p = ardupilot()
    params = p.make_params(vehicle, AP_FILES)
    core = p.make_core(vehicle, params)
    plant = make_plant("native", vehicle, ground_z_m=None)
    s = plant.initial_state(position_m=(0.0, 0.0, 5.0))
    core.start_airborne(0.0, s, 1e-3)
    core.set_mode(0.0, 20)
    return core, plant, s, params


def test_guid_timeout_levels_the_vehicle_and_holds_altitude_without_a_mode_change(vehicle: VehicleModel) -> None:
    core, plant, s, params = _guided_nogps_at_5_m(vehicle)
    hover = params.get("MOT_THST_HOVER")
    rolls, vz = [], []
    for k in range(3000):  # 0.4 rad/s of roll for 0.5 s (11 deg), then the companion falls silent
        t = k * 1e-3
        if t < 0.5:
            core.offboard_setpoint(Setpoint(t, "rates", hover, rates=(0.4, 0.0, 0.0)))
        s = plant.step_rotor(s, core.step(t, s, 1e-3), 1e-3)
        if t >= 2.0:
            rolls.append(quat_to_euler(s.attitude_q)[0])
            vz.append(s.velocity_m_s[2])
    timeout = params.get("GUID_TIMEOUT")  # 0.5 s in companion_guided.parm
    assert any(e.kind == "failsafe" and "GUID_TIMEOUT" in e.text for e in core.events)
    assert core.nav_state == "GUIDED_NOGPS" and timeout == pytest.approx(0.5)
    # level again (the swinging arm rocks it about that), neither climbing nor sinking: measured mean
    # roll 0.11 deg and |vz| up to 0.117 m/s over the last second; bounds 1 deg and 0.15 m/s
    assert abs(math.degrees(sum(rolls) / len(rolls))) < 1.0 and max(abs(v) for v in vz) < 0.15


def test_companion_flies_the_helix_on_the_ardupilot_personality_and_lands() -> None:
    """The companion's ArduPilot profile against the personality in lockstep: pose from
    LOCAL_POSITION_NED + ATTITUDE_QUATERNION, estimator on SERVO_OUTPUT_RAW, LAND at the end."""
    from companion.mission import load_mission
    from companion.service import CompanionService, ServiceConfig
    with RunningBridge(autopilot="ardupilot", params=AP_FILES, lockstep_timeout_s=0.5) as rb:
        cfg = ServiceConfig(connect=f"udpin:127.0.0.1:{rb.cfg.offboard_remote_port}",
                            stale_s=STALE_S, timeout_s=60.0, arm=True)
        res = CompanionService(cfg, load_vehicle(), FIRMWARE_PARAMS / "controllers" / "rates/ftc_thrust_axis_eso.toml",
                               load_mission(FIRMWARE_PARAMS / "missions" / "helix.toml")).run()
        summary = rb.stop()
    assert res.exit_code == 0 and res.summary["profile"] == "ardupilot"
    # lockstep is deterministic: 9.1 / 6.0 / 8.7 mm here (9.2 / 7.1 / 8.5 before ArduCopter's attitude
    # controller held the rates' integral, which the companion now cancels); bound +30 % of the old figures
    rmse = res.summary["rmse_m"]
    assert rmse[0] < 0.0120 and rmse[1] < 0.0093 and rmse[2] < 0.0111, rmse
    assert res.summary["motor_outputs"]["samples"] > 1000 and not res.summary["alarms"]
    assert [m["text"] for m in summary["mode_changes"]][-1].endswith("-> LAND (user request)")


def test_companion_on_arducopter_45_names_the_version_and_reads_raw_imu() -> None:
    """ArduCopter 4.5 has no HIGHRES_IMU: the companion says which version refused it, and reads RAW_IMU."""
    from companion.mission import load_mission
    from companion.service import CompanionService, ServiceConfig

    with RunningBridge(autopilot="ardupilot", ardupilot_version="4.5", params=AP_FILES, lockstep=False) as rb:
        cfg = ServiceConfig(connect=f"udpin:127.0.0.1:{rb.cfg.offboard_remote_port}",
                            stale_s=STALE_S, timeout_s=4.0, arm=False)
        res = CompanionService(cfg, load_vehicle(), FIRMWARE_PARAMS / "controllers" / "rates/ftc_thrust_axis_eso.toml",
                               load_mission(FIRMWARE_PARAMS / "missions" / "helix.toml")).run()
    events = " ".join(e["event"] for e in res.summary["events"])
    assert res.summary["autopilot_version"] == "4.5.7"
    assert "ArduPilot 4.5.7 has none (HIGHRES_IMU came with 4.6)" in events and "reads RAW_IMU instead" in events
    assert res.summary["samples"]["RAW_IMU"]["taken"] > 100


def test_gcs_failsafe_lands_when_the_companion_heartbeat_stops(vehicle: VehicleModel) -> None:
    """companion_guided.parm: FS_GCS_ENABLE 5 watching SYSID_MYGCS 1 (the companion), 2 s: a dead
    companion lands the vehicle instead of leaving it to drift after GUID_TIMEOUT."""
    p = ardupilot()
    params = p.make_params(vehicle, AP_FILES)
    core = p.make_core(vehicle, params)
    plant = make_plant("native", vehicle, ground_z_m=0.0)
    s = plant.initial_state(position_m=(0.0, 0.0, 3.0))
    core.start_airborne(0.0, s, 1e-3)
    core.set_mode(0.0, 20)
    hover = params.get("MOT_THST_HOVER")
    landed_at = None
    for k in range(20000):
        t = k * 1e-3
        if t < 1.0:  # the companion alive for 1 s: heartbeats and setpoints
            core.offboard_setpoint(Setpoint(t, "rates", hover, rates=(0.0, 0.0, 0.0)))
            if k % 100 == 0:
                core.gcs_seen(t)
        s = plant.step_rotor(s, core.step(t, s, 1e-3), 1e-3)
        if not core.armed and landed_at is None:
            landed_at = t
            break
    fs = [e for e in core.events if e.kind == "failsafe"]
    assert [e.text.split(":")[0] for e in fs] == ["GUID_TIMEOUT", "GCS heartbeat lost (FS_GCS_ENABLE 5)"]
    assert fs[1].t == pytest.approx(0.9 + 2.0, abs=0.01)  # the last heartbeat + FS_GCS_TIMEOUT
    assert landed_at is not None and s.position_m[2] == 0.0  # LAND: down at LAND_SPEED, then disarmed


def test_only_sysid_mygcs_heartbeats_feed_the_gcs_failsafe() -> None:
    with RunningBridge(autopilot="ardupilot", lockstep=False, params=AP_FILES) as rb:
        with rb.client("gcs") as gcs:  # a ground station, sysid 255: not what SYSID_MYGCS 1 watches
            for _ in range(3):
                gcs.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            gcs.wait(lambda m: m.get_type() == "HEARTBEAT")
        assert rb.bridge.core.gcs_last_t is None
        with rb.client("offboard", sysid=1, compid=191) as c:  # the companion
            c.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            c.wait(lambda m: m.get_type() == "HEARTBEAT")
            c.wait(lambda m: m.get_type() == "HEARTBEAT")
        assert rb.bridge.core.gcs_last_t is not None


def test_esc_telemetry_1_to_4_carries_the_rotor_speeds_and_the_companion_reads_it(tmp_path) -> None:
    """With max_rpm in the vehicle file the personality streams ArduPilot's ESC_TELEMETRY_1_TO_4 (rpm,
    no time stamp); the companion asks for it and takes each report as of the latest pose sample."""
    from companion.mission import load_mission
    from companion.service import CompanionService, ServiceConfig
    from companion.vehicle import DEFAULT_VEHICLE

    text = DEFAULT_VEHICLE.read_text().replace("thr_mdl_fac = 0.0", "thr_mdl_fac = 0.0\nmax_rpm = 9000.0", 1)
    vfile = tmp_path / "vehicle_rpm.toml"
    vfile.write_text(text)
    with RunningBridge(autopilot="ardupilot", lockstep=False, params=AP_FILES, vehicle=vfile) as rb:
        cfg = ServiceConfig(connect=f"udpin:127.0.0.1:{rb.cfg.offboard_remote_port}",
                            stale_s=STALE_S, timeout_s=4.0, arm=False)
        res = CompanionService(cfg, load_vehicle(vfile),
                               FIRMWARE_PARAMS / "controllers" / "rates/ftc_thrust_axis_eso.toml",
                               load_mission(FIRMWARE_PARAMS / "missions" / "helix.toml")).run()
        msg = rb.bridge.build("ESC_TELEMETRY_1_TO_4")  # (the test client's common dialect cannot decode it)
    assert list(msg.rpm) == [0, 0, 0, 0]  # disarmed
    assert res.summary["motor_outputs"]["esc_reports"] > 100
    assert res.summary["stream_rates_hz"]["ESC_TELEMETRY_1_TO_4"] > 200


@pytest.mark.parametrize("field, climb_m_s", [(0.5, 0.0), (0.75, 1.25)])
def test_without_guid_options_bit_3_the_thrust_field_is_a_climb_rate(vehicle: VehicleModel, field: float,
                                                                      climb_m_s: float) -> None:
    """GUID_OPTIONS 0: SET_ATTITUDE_TARGET's thrust is a climb rate, 0.5 holding, 1 = PILOT_SPEED_UP
    (2.5 m/s): what the companion refuses to fly on (mode_guided.cpp)."""
    p = ardupilot()
    params = p.make_params(vehicle, [AP / "sitl_no_rc.parm"])  # ArduCopter's GUID_OPTIONS 0
    core = p.make_core(vehicle, params)
    plant = make_plant("native", vehicle, ground_z_m=None)
    s = plant.initial_state(position_m=(0.0, 0.0, 5.0))
    core.start_airborne(0.0, s, 1e-3)
    core.set_mode(0.0, 20)
    for k in range(3000):
        t = k * 1e-3
        core.offboard_setpoint(Setpoint(t, "attitude", field))
        s = plant.step_rotor(s, core.step(t, s, 1e-3), 1e-3)
    # measured -0.013 and 1.291 m/s after 3 s (the arm swinging); within 0.1 m/s
    assert s.velocity_m_s[2] == pytest.approx(climb_m_s, abs=0.1)


def test_demo_flight_on_the_ardupilot_personality_flies_as_the_px4_one(tmp_path) -> None:
    """`make demo-ardupilot`'s flights (lockstep, subprocesses, a 30 % loss on rotor 1 from 1 s into the
    helix) beside the same controller on the PX4 personality: the FTC within 1.3x of PX4's RMSE on every
    axis, beating the PID on z, and the estimator naming rotor 1 from SERVO_OUTPUT_RAW. ArduCopter holds
    the integral of the rates sent; the companion's rates cancel that hold (control/autopilot_target.py).
    Measured (ftc_rates_thrust_axis_eso): ArduPilot 10.9 / 6.2 / 13.9 mm, PX4 8.6 / 9.6 / 20.7 mm;
    pid_rates_paper_c1_8 on ArduPilot 14.5 / 13.9 / 30.9 mm; rotor 1 0.96 s after the onset, 0.696."""
    from sitl.harness.demo import fly

    gains = FIRMWARE_PARAMS / "controllers" / "rates/ftc_thrust_axis_eso.toml"
    ftc = fly("ftc", workdir=tmp_path, gains=gains, autopilot="ardupilot")
    (tmp_path / "pid").mkdir()
    pid = fly("pid", workdir=tmp_path / "pid", gains=FIRMWARE_PARAMS / "controllers" / "rates/pid_paper_c1_8.toml",
              autopilot="ardupilot")
    (tmp_path / "px4").mkdir()
    px4 = fly("ftc", workdir=tmp_path / "px4", gains=gains)
    for r in (ftc, pid):
        assert r["exit_code"] == 0 and r["phase"] == "done" and r["fault"]["confirmed"]
        assert r["profile"] == "ardupilot" and r["alarms"] and r["alarms"][0]["rotor"] == 1
        assert abs(r["rho_hat"][0] - 0.7) < 0.03 and min(r["rho_hat"][1:]) > 0.97, r["rho_hat"]
    assert px4["exit_code"] == 0 and px4["profile"] == "px4"
    assert all(a < 1.3 * p for a, p in zip(ftc["rmse_m"], px4["rmse_m"], strict=True)), (ftc["rmse_m"], px4["rmse_m"])
    assert ftc["rmse_m"][2] < 0.6 * pid["rmse_m"][2]


def test_guid_timeout_levels_at_the_yaw_it_has_not_north(vehicle: VehicleModel) -> None:
    """ModeGuided::angle_control_run (ArduCopter 4.5.2 on, PR #26407): after GUID_TIMEOUT the vehicle
    levels at the yaw it had, where the earlier code turned it to north. The companion yaws the vehicle
    at 0.5 rad/s for 1 s, then falls silent (GUID_TIMEOUT 0.5 s): the yaw held is the 0.36 rad it had at
    the timeout, and the heading swings about it (the swinging arm; measured mean over the last 5 s
    0.35 rad). Asserted: the held yaw more than 0.15 rad from north, the mean within 3 deg of it."""
    core, plant, s, params = _guided_nogps_at_5_m(vehicle)
    hover = params.get("MOT_THST_HOVER")
    yaws = []
    for k in range(10000):
        t = k * 1e-3
        if t < 1.0:
            core.offboard_setpoint(Setpoint(t, "rates", hover, rates=(0.0, 0.0, 0.5)))
        s = plant.step_rotor(s, core.step(t, s, 1e-3), 1e-3)
        if k >= 5000:
            yaws.append(quat_to_euler(s.attitude_q)[2])
    assert any(e.kind == "failsafe" and "GUID_TIMEOUT" in e.text for e in core.events)
    assert abs(core.level_yaw_rad) > 0.15
    assert abs(math.degrees(sum(yaws) / len(yaws) - core.level_yaw_rad)) < 3.0


def test_ill_defined_attitude_targets_are_rejected_as_arducopter_does() -> None:
    """handle_message_set_attitude_target: THROTTLE_IGNORE, a partial rate mask and a quaternion in use
    off unit length by more than 1e-3 stop the vehicle (REJECTED); all rates ignored with an attitude,
    or all rates given with the attitude ignored, are taken; PX4's reading takes the partial mask."""
    from sitl.bridge.offboard_input import REJECTED, ardupilot_attitude_target, attitude_target
    from sitl.mavlink_io import mavlink as mav

    def msg(mask: int, q: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0)) -> Any:
        return mav.MAVLink_set_attitude_target_message(0, 1, 1, mask, list(q), 0.1, 0.0, 0.0, 0.5)

    assert ardupilot_attitude_target(msg(128 | 64), 0.0) == REJECTED
    assert ardupilot_attitude_target(msg(128 | 4), 0.0) == REJECTED  # yaw rate ignored alone
    assert ardupilot_attitude_target(msg(7, (1.01, 0.0, 0.0, 0.0)), 0.0) == REJECTED
    assert ardupilot_attitude_target(msg(7, (1.0005, 0.0, 0.0, 0.0)), 0.0) != REJECTED
    assert not isinstance(ardupilot_attitude_target(msg(128), 0.0), str)
    assert not isinstance(attitude_target(msg(128 | 4), 0.0), str)  # PX4 holds the yaw rate instead


def test_a_rejected_setpoint_levels_the_vehicle_in_guided_nogps(vehicle: VehicleModel) -> None:
    """After an ill-defined message the vehicle levels at once: without it, the last rate setpoint
    (0.4 rad/s of roll) would hold until GUID_TIMEOUT (0.5 s). Roll 0.4 s after the message, measured:
    1.0 deg with the rejection, 15.6 deg without it. Asserted: under 2 deg."""
    core, plant, s, params = _guided_nogps_at_5_m(vehicle)
    hover = params.get("MOT_THST_HOVER")
    for k in range(700):  # rolling at 0.4 rad/s for 0.3 s, then an ill-defined message
        t = k * 1e-3
        if t < 0.3:
            core.offboard_setpoint(Setpoint(t, "rates", hover, rates=(0.4, 0.0, 0.0)))
        elif k == 300:
            core.reject_setpoint(t)
        s = plant.step_rotor(s, core.step(t, s, 1e-3), 1e-3)
    assert core.setpoint is None and any("ill-defined" in e.text for e in core.events)
    assert abs(math.degrees(quat_to_euler(s.attitude_q)[0])) < 2.0


class _HoverOverMavlink:
    """The ArduPilot personality hovering at 5 m (a helix of radius 0, the arm held) in real time,
    switched to GUIDED_NOGPS by the offboard client, ATTITUDE and SERVO_OUTPUT_RAW at 50 Hz."""

    def __init__(self, tmp_path: Any) -> None:
        import contextlib
        import dataclasses

        from sitl.campaign.files import scenario_toml
        from sitl.scenario import load_scenario

        scen = load_scenario(FIRMWARE_PARAMS / "scenarios" / "nofault.toml")
        hover_ref = dataclasses.replace(scen.trajectory, radius_m=0.0, climb_m_s=0.0, origin_m=(0.0, 0.0, 5.0))
        scen = dataclasses.replace(scen, trajectory=hover_ref, initial_position_m=(0.0, 0.0, 5.0), duration_s=30.0)
        (tmp_path / "s.toml").write_text(scenario_toml(scen))
        (tmp_path / "arm.parm").write_text("SIM_ARM_EN 0\n")
        self.hover = ardupilot().make_params(load_vehicle(), AP_FILES).get("MOT_THST_HOVER")
        self.stack = contextlib.ExitStack()
        self.rb = self.stack.enter_context(RunningBridge(
            autopilot="ardupilot", lockstep=False, params=[*AP_FILES, tmp_path / "arm.parm"],
            scenario=tmp_path / "s.toml", start="reference", hold_s=0.2))
        self.c = self.stack.enter_context(self.rb.client("offboard"))
        self.g = self.stack.enter_context(self.rb.client("gcs"))
        c = self.c
        c.wait(lambda m: m.get_type() == "HEARTBEAT")
        for mid in (mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW):
            c.mav.command_long_send(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mid, 20000, 0, 0, 0, 0, 0)
            assert _ack(c, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL).result == mavlink.MAV_RESULT_ACCEPTED
        c.mav.command_long_send(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 20, 0, 0, 0, 0, 0)
        assert _ack(c, mavlink.MAV_CMD_DO_SET_MODE).result == mavlink.MAV_RESULT_ACCEPTED
        self.t0 = time.monotonic()
        self.seen: list[tuple[float, Any]] = []

    def t(self) -> float:
        return time.monotonic() - self.t0

    def step(self, rates: tuple[float, float, float] | None, thrust: float) -> None:
        """One 20 ms cycle: a setpoint (None: silence), and what came in."""
        if rates is not None:
            self.c.mav.set_attitude_target_send(0, 1, 1, 128, [1.0, 0.0, 0.0, 0.0], *rates, thrust)
        self.c.pump()
        while self.c.inbox:
            self.seen.append((self.t(), self.c.inbox.pop(0)))
        time.sleep(0.02)

    def close(self) -> None:
        self.stack.close()


def test_over_mavlink_zero_rate_targets_hold_the_attitude_through_a_step_disturbance(tmp_path) -> None:
    """What a companion meets: GUIDED_NOGPS over MAVLink, SET_ATTITUDE_TARGET with zero body rates and
    the hover thrust at 50 Hz, then a 0.8 N thrust bias on rotor 1 set by a ground station (SIM_MOT1_BIAS,
    a roll and pitch torque step), the arm held. ArduCopter holds the attitude it integrated. Measured:
    mean tilt 0.48 deg before the step, 0.43 deg over the last second (in process 0.52 and 0.43,
    tests/test_conformance_ardupilot.py; a loop on rates alone is left 4.5 deg off). Bound: within 1 deg
    (the run is in real time on a shared machine)."""
    h = _HoverOverMavlink(tmp_path)
    try:
        biased = False
        while h.t() < 4.0:
            h.step((0.0, 0.0, 0.0), h.hover)
            if not biased and h.t() > 1.5:
                h.g.mav.param_set_send(1, 1, b"SIM_MOT1_BIAS", 0.8, mavlink.MAV_PARAM_TYPE_REAL32)
                biased = True
    finally:
        h.close()
    tilts = [(t, math.degrees(math.hypot(m.roll, m.pitch))) for t, m in h.seen if m.get_type() == "ATTITUDE"]
    before = [x for t, x in tilts if 1.0 < t < 1.5]
    after = [x for t, x in tilts if t > 3.0]
    assert before and after
    assert abs(sum(after) / len(after) - sum(before) / len(before)) < 1.0, (before, after)


def test_over_mavlink_guid_timeout_levels_at_the_yaw_it_has(tmp_path) -> None:
    """0.5 rad/s of yaw for 1 s over MAVLink, then silence: ArduCopter keeps the last rates until
    GUID_TIMEOUT (0.5 s), then levels at the yaw the vehicle had (4.6, PR #26407), not north. The slow
    yaw loop of this vehicle overshoots it and settles over seconds. Measured: 47.7 deg at the timeout,
    a mean of 42.8 deg from 4 to 7 s (in process: the mean over 5 s within 3 deg of it). Asserted: within
    8 deg, both more than 15 deg from north."""
    h = _HoverOverMavlink(tmp_path)
    try:
        while h.t() < 7.0:
            h.step((0.0, 0.0, 0.5) if h.t() < 1.0 else None, h.hover)
    finally:
        h.close()
    yaw = [(t, math.degrees(m.yaw)) for t, m in h.seen if m.get_type() == "ATTITUDE"]
    at_timeout = [y for t, y in yaw if 1.45 < t < 1.6]
    late = [y for t, y in yaw if t > 4.0]
    assert at_timeout and late
    mean_late = sum(late) / len(late)
    assert abs(at_timeout[-1]) > 15.0 and abs(mean_late) > 15.0
    assert abs(mean_late - at_timeout[-1]) < 8.0, (at_timeout, late)


def test_over_mavlink_the_collective_rises_under_thr_mix_when_roll_saturates_at_low_throttle(tmp_path) -> None:
    """ATC_THR_MIX_MAX in flight: at thrust 0.08 with a large roll-rate demand the mixer raises the
    collective to keep roll authority (without THR_MIX it would scale the roll down and keep the
    collective at the throttle). Over MAVLink, the mean of the four outputs (SERVO_OUTPUT_RAW) with the
    demand against without it, each over 0.2 s: measured 1379 against 1214 us; asserted: higher by more
    than 40 us."""
    h = _HoverOverMavlink(tmp_path)
    try:
        while h.t() < 1.0:  # flying: the mix slews to ATC_THR_MIX_MAX
            h.step((0.0, 0.0, 0.0), h.hover)
        quiet_from = h.t()
        while h.t() < quiet_from + 0.2:
            h.step((0.0, 0.0, 0.0), 0.08)
        roll_from = h.t()
        while h.t() < roll_from + 0.2:
            h.step((6.0, 0.0, 0.0), 0.08)
    finally:
        h.close()

    def mean_pwm(lo: float, hi: float) -> float:
        rows = [(m.servo1_raw + m.servo2_raw + m.servo3_raw + m.servo4_raw) / 4.0 for t, m in h.seen
                if m.get_type() == "SERVO_OUTPUT_RAW" and lo + 0.05 < t < hi]
        assert rows
        return sum(rows) / len(rows)

    quiet, rolling = mean_pwm(quiet_from, roll_from), mean_pwm(roll_from, roll_from + 0.2)
    assert rolling > quiet + 40.0, (quiet, rolling)
