"""The SITL bridge over real UDP on 127.0.0.1. Every wait is bounded; every bridge stops."""

from __future__ import annotations

import itertools
import math
import os
import random
import struct
import time

import pytest
from mavclient import Client, RunningBridge, mavlink

from sitl.autopilot.core import decode_custom_mode


def stream(c: Client, seconds: float, thrust: float, mask: int = 128, on_msg=None, rate=(0.0, 0.0, 0.0)) -> None:
    """Answer ATTITUDE_QUATERNION with a rates setpoint for ``seconds`` of sim time."""
    start = None

    def answer(m) -> bool:
        nonlocal start
        if m.get_type() != "ATTITUDE_QUATERNION":
            if on_msg:
                on_msg(m)
            return False
        start = m.time_boot_ms if start is None else start
        c.rates(m.time_boot_ms, *rate, thrust, mask)
        return (m.time_boot_ms - start) / 1000.0 >= seconds

    assert c.wait(answer, timeout=30.0) is not None


def test_heartbeat_fields_and_mode_decoding() -> None:
    with RunningBridge(lockstep=False) as rb, rb.client() as c:
        hb = c.wait_type("HEARTBEAT")
        assert hb.type == mavlink.MAV_TYPE_QUADROTOR and hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
        assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        assert hb.system_status == mavlink.MAV_STATE_STANDBY
        assert decode_custom_mode(hb.custom_mode) == (4, 3)  # AUTO.LOITER (Hold) at boot
        assert hb.custom_mode == 50593792
        assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1


def test_full_parameter_download_is_consistent() -> None:
    with RunningBridge(lockstep=False) as rb, rb.client("gcs") as c:
        c.mav.param_request_list_send(1, 1)
        got: dict[int, object] = {}
        count = None
        while True:
            m = c.wait_type("PARAM_VALUE", timeout=5.0)
            assert m is not None, f"download stalled after {len(got)} of {count}"
            count = m.param_count
            got[m.param_index] = m
            if len(got) == count:
                break
        assert set(got) == set(range(count))
        assert len({m.param_id for m in got.values()}) == count
        v = {m.param_id: m for m in got.values()}
        assert v["COM_OF_LOSS_T"].param_value == pytest.approx(1.0)
        # INT32 travels byte-wise, as PX4 sends it
        obl = v["COM_OBL_RC_ACT"]
        assert obl.param_type == 6
        assert struct.unpack("<i", struct.pack("<f", obl.param_value))[0] == 0
        assert struct.unpack("<i", struct.pack("<f", v["MAV_SYS_ID"].param_value))[0] == 1


def test_param_set_echo_and_refusal() -> None:
    with RunningBridge(lockstep=False) as rb, rb.client("gcs") as c:
        c.mav.param_set_send(1, 1, b"COM_OF_LOSS_T", 0.5, 9)
        m = c.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "COM_OF_LOSS_T")
        assert m.param_value == pytest.approx(0.5)
        c.mav.param_set_send(1, 1, b"COM_OF_LOSS_T", 99.0, 9)  # range 0..60: refused, echo unchanged
        m = c.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "COM_OF_LOSS_T")
        assert m.param_value == pytest.approx(0.5)
        c.mav.param_set_send(1, 1, b"NO_SUCH_PARAM", 1.0, 9)
        st = c.wait(lambda m: m.get_type() == "STATUSTEXT" and "unknown parameter" in m.text)
        assert st is not None
        # INT32 set byte-wise (PX4 clients) and as a plain float (others) both work
        c.mav.param_set_send(1, 1, b"COM_OBL_RC_ACT", struct.unpack("<f", struct.pack("<i", 4))[0], 6)
        m = c.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "COM_OBL_RC_ACT")
        assert struct.unpack("<i", struct.pack("<f", m.param_value))[0] == 4
        c.mav.param_set_send(1, 1, b"COM_OBL_RC_ACT", 5.0, 6)
        m = c.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "COM_OBL_RC_ACT")
        assert struct.unpack("<i", struct.pack("<f", m.param_value))[0] == 5


def test_offboard_refused_without_stream_accepted_with_one_and_arming_rules() -> None:
    with RunningBridge(lockstep=False) as rb, rb.client() as c:
        ack = c.command(mavlink.MAV_CMD_DO_SET_MODE, 29, 6, 0)
        assert ack.result == mavlink.MAV_RESULT_DENIED
        ack = c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 6)  # AUTO.LAND: arming not allowed there
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        ack = c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0)
        assert ack.result == mavlink.MAV_RESULT_DENIED
        assert c.wait(lambda m: m.get_type() == "STATUSTEXT" and "Arming denied" in m.text) is not None
        stream(c, 0.3, 0.0)
        ack = c.command(mavlink.MAV_CMD_DO_SET_MODE, 29, 6, 0)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        hb = c.wait(lambda m: m.get_type() == "HEARTBEAT" and decode_custom_mode(m.custom_mode) == (6, 0), 3.0)
        assert hb is not None
        stream(c, 0.2, 0.0)
        ack = c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, math.nan)  # NaN in an unused param: fine
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        beats = []
        stream(c, 1.2, 0.0, on_msg=lambda m: beats.append(m) if m.get_type() == "HEARTBEAT" else None)
        assert beats and beats[-1].base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        assert beats[-1].system_status == mavlink.MAV_STATE_ACTIVE
        ack = c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 7)  # neither 0 nor 1
        assert ack.result == mavlink.MAV_RESULT_DENIED
        ack = c.command(12345)
        assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED


def test_throttle_ignore_is_not_proof_of_life() -> None:
    with RunningBridge(lockstep=False) as rb, rb.client() as c:
        stream(c, 0.3, 0.5, mask=128 | 64)
        assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 29, 6, 0).result == mavlink.MAV_RESULT_DENIED


def test_lockstep_offboard_loss_fails_safe_within_the_timeout() -> None:
    with RunningBridge(lockstep=True, frame_hz=250.0) as rb, rb.client() as c:
        c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 4000)
        assert c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 245, 1e6).result == mavlink.MAV_RESULT_ACCEPTED
        gcs = rb.client("gcs")
        gcs.mav.param_set_send(1, 1, b"COM_OBL_RC_ACT", struct.unpack("<f", struct.pack("<i", 4))[0], 6)  # Land
        assert gcs.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "COM_OBL_RC_ACT") is not None
        gcs.close()
        stream(c, 0.5, 0.0)
        assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 29, 6, 0).result == mavlink.MAV_RESULT_ACCEPTED
        assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0).result == mavlink.MAV_RESULT_ACCEPTED
        stream(c, 2.0, 0.6)  # climb, then silence
        hb = c.wait(lambda m: m.get_type() == "HEARTBEAT" and decode_custom_mode(m.custom_mode) == (4, 6), 20.0)
        assert hb is not None
        summary = rb.stop()
    fs = [e for e in summary["mode_changes"] if "offboard signal lost" in e["text"]]
    assert fs and "AUTO_LAND" in fs[0]["text"]
    # a setpoint is stamped with the sim time it arrived at (as PX4 does); the failsafe must fire
    # COM_OF_LOSS_T after the last one, within one control period (1 ms)
    delay = fs[0]["t"] - summary["last_setpoint_s"]
    assert 1.0 - 1e-6 <= delay <= 1.0 + 0.001 + 1e-6


@pytest.mark.parametrize("stamp", ["own_clock_ahead", "unstamped"])
def test_lockstep_runs_a_client_whose_setpoints_are_not_on_the_sim_clock(stamp: str) -> None:
    """Only the companion stamps its answers with the ODOMETRY time; a client on its own uptime
    (ahead of the sim, which starts with its first packet) or sending 0 must not make every frame
    wait out the lockstep bound."""
    with RunningBridge(lockstep=True, frame_hz=250.0) as rb, rb.client() as c:
        c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 4000)
        t0 = time.monotonic()
        n = 0

        def answer(m) -> bool:
            nonlocal n
            if m.get_type() != "ATTITUDE_QUATERNION":
                return False
            n += 1
            c.rates(m.time_boot_ms + 600_000 if stamp == "own_clock_ahead" else 0, 0.0, 0.0, 0.0, 0.0)
            return m.time_boot_ms >= 2000
        assert c.wait(answer, timeout=30.0) is not None
        wall = time.monotonic() - t0
        summary = rb.stop()
    assert wall < 10.0, wall  # 2 s of sim; a 50 ms wait per frame would take 25 s
    assert summary["lockstep_timeouts"] < 10
    if stamp == "unstamped":
        # one per awaited frame that this thread answered in time (ODOMETRY at 30 Hz: ~60 in 2 s on an
        # idle machine, 33 once under the full suite, when this thread shares the GIL with a busier run)
        assert summary["foreign_clock_setpoints"] > 20


def test_failure_injection_denied_then_effective() -> None:
    with RunningBridge(lockstep=False) as rb, rb.client() as c:
        ack = c.command(mavlink.MAV_CMD_INJECT_FAILURE, mavlink.FAILURE_UNIT_SYSTEM_MOTOR, 1, 1)
        assert ack.result == mavlink.MAV_RESULT_DENIED
        gcs = rb.client("gcs")
        gcs.mav.param_set_send(1, 1, b"SYS_FAILURE_EN", struct.unpack("<f", struct.pack("<i", 1))[0], 6)
        assert gcs.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "SYS_FAILURE_EN") is not None
        gcs.close()
        c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS, 20000)
        stream(c, 0.3, 0.0)
        assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 29, 6, 0).result == mavlink.MAV_RESULT_ACCEPTED
        assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0).result == mavlink.MAV_RESULT_ACCEPTED
        stream(c, 1.5, 0.6)
        ack = c.command(mavlink.MAV_CMD_INJECT_FAILURE, mavlink.FAILURE_UNIT_SYSTEM_MOTOR, 1, 1)  # motor 1 off
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        att = []
        stream(c, 0.4, 0.6, on_msg=lambda m: att.append(m) if m.get_type() == "ATTITUDE" else None)
        assert att, "no ATTITUDE during the failure"
        last = att[-1]
        # motor 1 (front-right) off: the vehicle rolls right and pitches nose-down (FRD: roll > 0, pitch < 0)
        assert abs(last.roll) > 0.05 or abs(last.pitch) > 0.05
        out = c.wait_type("ACTUATOR_OUTPUT_STATUS")
        assert out is not None and out.active == 8  # PX4 puts its output count there
        # PWM microseconds (PX4 SITL: 1000..2000); the rate controller fights the dead motor: its
        # neighbours' commands differ by more than 20 % of the range
        assert all(1000 <= x <= 2000 for x in out.actuator[:4])
        assert max(out.actuator[:4]) - min(out.actuator[:4]) > 200
        summary = rb.stop()
    assert summary["faults_applied"] and summary["faults_applied"][0]["motor"] == 1


def test_torque_input_needs_sim_torque_en() -> None:
    with RunningBridge(lockstep=False) as rb, rb.client() as c:
        gcs = rb.client("gcs")
        gcs.mav.param_set_send(1, 1, b"SIM_TORQUE_EN", struct.unpack("<f", struct.pack("<i", 1))[0], 6)
        assert gcs.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "SIM_TORQUE_EN") is not None
        gcs.close()
        stream(c, 0.3, 0.0)
        assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 29, 6, 0).result == mavlink.MAV_RESULT_ACCEPTED
        assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0).result == mavlink.MAV_RESULT_ACCEPTED
        stream(c, 1.0, 0.6)

        def torque(m) -> bool:
            if m.get_type() == "ATTITUDE_QUATERNION":
                c.mav.set_actuator_control_target_send(m.time_boot_ms * 1000, 0, 1, 1,
                                                       [0.05, 0.0, 0.0, 0.6, 0, 0, 0, 0])
            return m.get_type() == "ATTITUDE" and m.rollspeed > 1.0

        assert c.wait(torque, timeout=10.0) is not None  # a positive roll torque spins it up (FRD roll)


def test_signing_rejects_unsigned_setpoints(tmp_path) -> None:
    key = os.urandom(32)
    kf = tmp_path / "key.bin"
    kf.write_bytes(key)
    with RunningBridge(lockstep=False, signing_key=kf) as rb:
        with rb.client() as bad:  # unsigned: its setpoints are rejected and do not count
            bad.wait_type("HEARTBEAT")
            for k in range(50):
                bad.rates(k, 0.0, 0.0, 0.0, 0.3)
            assert bad.command(mavlink.MAV_CMD_DO_SET_MODE, 29, 6, 0, timeout=1.0) is None  # not even acked
        with rb.client(key=key) as good:
            hb = good.wait_type("HEARTBEAT")
            assert hb is not None  # the bridge signs: our signed link accepted it
            stream(good, 0.3, 0.0)
            assert good.command(mavlink.MAV_CMD_DO_SET_MODE, 29, 6, 0).result == mavlink.MAV_RESULT_ACCEPTED
        summary = rb.stop()
    assert summary["rejected_signing"] >= 50


def test_fuzz_never_crashes_and_telemetry_keeps_flowing() -> None:
    rng = random.Random(7)
    with RunningBridge(lockstep=False) as rb, rb.client() as c:
        c.wait_type("HEARTBEAT")
        good = mavlink.MAVLink_set_attitude_target_message(0, 1, 1, 128, [1, 0, 0, 0], 0, 0, 0, 0.5).pack(c.mav)
        nan_msg = mavlink.MAVLink_set_attitude_target_message(0, 1, 1, 128, [1, 0, 0, 0], math.nan, 0, 0, 0.5)
        nan_frame = nan_msg.pack(c.mav)
        targets = [("127.0.0.1", rb.cfg.offboard_port), ("127.0.0.1", rb.cfg.gcs_port)]
        for k in range(3000):
            kind = k % 5
            if kind == 0:
                data = bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 300)))
            elif kind == 1:
                data = good[: rng.randint(1, len(good) - 1)]  # truncated
            elif kind == 2:
                b = bytearray(good)
                b[-1] ^= 0xFF  # bad CRC
                data = bytes(b)
            elif kind == 3:
                b = bytearray(good)
                b[7] = 0xEE  # unknown message id
                data = bytes(b)
            else:
                data = nan_frame
            c.link.sock.sendto(data, targets[k % 2])
            if k % 100 == 99:
                time.sleep(0.005)  # paced: a flood larger than the socket buffer would just be lost
        c.inbox.clear()
        hb = c.wait_type("HEARTBEAT", timeout=5.0)
        att = c.wait_type("ATTITUDE", timeout=5.0)
        assert hb is not None and att is not None
        summary = rb.stop()
    # random, truncated, bad CRC, unknown id: 600 each (allowing a little loss on a busy loopback)
    assert summary["malformed_dropped"] >= 0.95 * 2400
    assert summary["invalid_setpoints"] >= 0.95 * 600  # the NaN setpoints
    assert summary["final"]["position_m"] == [0.0, 0.0, 0.0]  # nothing moved the vehicle
    assert not summary["final"]["armed"]


def test_tlog_parses_with_pymavlink(tmp_path) -> None:
    from pymavlink import mavutil

    path = tmp_path / "run.tlog"
    with RunningBridge(lockstep=False, tlog=path) as rb, rb.client() as c:
        c.wait_type("HEARTBEAT")
        c.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 148)
        rb.stop()
    log = mavutil.mavlink_connection(str(path))
    types = set()
    while (m := log.recv_match()) is not None:
        types.add(m.get_type())
    assert {"HEARTBEAT", "ATTITUDE", "COMMAND_LONG", "COMMAND_ACK", "AUTOPILOT_VERSION"} <= types


def test_lockstep_tlog_stamps_advance_with_sim_time(tmp_path) -> None:
    """in lockstep the tlog's clock is the start's wall clock plus sim time, so the
    bridge's 1 Hz (sim time) HEARTBEATs are 1 s apart in the tlog however fast the run went."""
    from pymavlink import mavutil

    path = tmp_path / "lockstep.tlog"
    with RunningBridge(lockstep=True, tlog=path, duration_s=4.0) as rb, rb.client() as c:
        c.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        rb.thread.join(timeout=30)  # no setpoints: the lockstep runs free to its duration
        summary = rb.stop()
    assert summary["sim_time_s"] == pytest.approx(4.0)
    log = mavutil.mavlink_connection(str(path))
    stamps = []
    while (m := log.recv_match(type="HEARTBEAT")) is not None:
        if m.get_srcSystem() == 1 and m.get_srcComponent() == 1:
            stamps.append(m._timestamp)
    gaps = [b - a for a, b in itertools.pairwise(stamps)]
    # one per link per second after the start (the announce phase before it is at 10 Hz wall)
    sim_gaps = [g for g in gaps if g > 0.5]
    # (1 s, or one 4 ms frame more: the next heartbeat is due 1 s after the frame that sent one)
    assert len(sim_gaps) >= 3 and all(g == pytest.approx(1.002, abs=0.0025) for g in sim_gaps), gaps


def test_autopilot_version_and_timesync() -> None:
    with RunningBridge(lockstep=False) as rb, rb.client() as c:
        seen = []
        ack = c.command(mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1, on_msg=seen.append)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        v = next((m for m in seen if m.get_type() == "AUTOPILOT_VERSION"), None) or c.wait_type("AUTOPILOT_VERSION")
        assert v.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        c.mav.timesync_send(0, 123456789)
        ts = c.wait(lambda m: m.get_type() == "TIMESYNC" and m.ts1 == 123456789)
        assert ts is not None and ts.tc1 > 0


def _inject_args(port: int, **kw):
    import argparse

    base = dict(connect=f"udpin:127.0.0.1:{port}", motor=2, effectiveness=None, bias=None, at=None, off=False,
                clear=False, standard=False, type="slow", timeout=3.0)
    base.update(kw)
    return argparse.Namespace(**base)


def test_sitl_inject_confirms_denies_and_times_out(capsys) -> None:
    from mavclient import free_udp_ports

    from sitl.inject import run_inject

    with RunningBridge(lockstep=False) as rb:
        port = rb.cfg.gcs_remote_port
        assert run_inject(_inject_args(port, effectiveness=0.5, bias=-0.2, at=3.0)) == 0
        fs = rb.bridge.plant.faults
        eff, bias, _ = fs.rotor_effects(5.0)
        assert eff[1] == pytest.approx(0.5) and bias[1] == pytest.approx(-0.2)
        assert fs.rotor_effects(2.0)[0][1] == 1.0  # not before --at
        assert run_inject(_inject_args(port, effectiveness=1.5)) == 2  # out of range: refused locally
        assert run_inject(_inject_args(port, standard=True, off=True)) == 2  # SYS_FAILURE_EN = 0: denied
        assert "denied" in capsys.readouterr().err
        assert run_inject(_inject_args(port, clear=True)) == 0
        assert rb.bridge.plant.faults.rotor_effects(5.0)[0][1] == 1.0
    nobody = free_udp_ports(1)[0]
    assert run_inject(_inject_args(nobody, effectiveness=0.5, timeout=0.5)) == 1
    assert "no vehicle heartbeat" in capsys.readouterr().err


def test_real_vehicle_params_keep_failure_injection_off_and_the_sitl_file_turns_it_on() -> None:
    """the PX4 file meant for real vehicles is safe as shipped; injection needs the SITL file."""
    from companion.params import read_param_file
    from companion.vehicle import FIRMWARE_PARAMS
    from sitl.inject import run_inject

    px4 = FIRMWARE_PARAMS / "px4"
    assert {e.name: e.value for e in read_param_file(px4 / "companion_offboard.params")}["SYS_FAILURE_EN"] == 0
    with RunningBridge(lockstep=False, params=[px4 / "companion_offboard.params"]) as rb:
        assert run_inject(_inject_args(rb.cfg.gcs_remote_port, standard=True, off=True)) == 2  # denied
    with RunningBridge(lockstep=False, params=[px4 / "companion_offboard.params",
                                               px4 / "sitl_failure_injection.params"]) as rb:
        assert run_inject(_inject_args(rb.cfg.gcs_remote_port, standard=True, off=True)) == 0
        assert rb.bridge.faults_applied and rb.bridge.faults_applied[0]["source"] == "MAV_CMD_INJECT_FAILURE"


def test_attitude_setpoint_type_mask_7_reaches_the_commanded_attitude() -> None:
    from companion.link import frames
    from companion.rotation import euler_to_quat

    roll_ned = 0.2  # FRD/NED roll, right wing down
    q_ned = euler_to_quat(*frames.euler_internal_to_ned(roll_ned, 0.0, 0.0))
    with RunningBridge(lockstep=False) as rb, rb.client() as c:
        stream(c, 0.3, 0.0)
        assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 29, 6, 0).result == mavlink.MAV_RESULT_ACCEPTED
        assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0).result == mavlink.MAV_RESULT_ACCEPTED
        stream(c, 1.0, 0.6)

        att = []

        def hold(m) -> bool:
            if m.get_type() == "ATTITUDE_QUATERNION":
                c.mav.set_attitude_target_send(m.time_boot_ms, 1, 1, 7, list(q_ned), 0, 0, 0, 0.55)
            if m.get_type() == "ATTITUDE":
                att.append(m)
            return len(att) > 120  # ~1.2 s at 100 Hz

        assert c.wait(hold, timeout=15.0) is not None
        assert att[-1].roll == pytest.approx(roll_ned, abs=0.03)  # MC_ROLL_P = 6.5 settles in < 1 s
        assert abs(att[-1].pitch) < 0.03


def test_commands_for_another_system_are_ignored() -> None:
    with RunningBridge(lockstep=False) as rb, rb.client() as c:
        c.wait_type("HEARTBEAT")
        c.mav.command_long_send(42, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 21196, 0, 0, 0, 0, 0)
        assert c.wait(lambda m: m.get_type() == "COMMAND_ACK", timeout=1.0) is None
        summary = rb.stop()
    assert summary["ignored_other_system"] >= 1 and not summary["final"]["armed"]


def test_repeated_commands_are_answered_as_the_first_idempotent_as_px4() -> None:
    """A command client resends when an ACK is lost: the repeat must not fail where the
    first succeeded (PX4's commander accepts arming an armed vehicle and the mode it is in)."""
    with RunningBridge(lockstep=False) as rb, rb.client() as c:
        for cmd, params in ((mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (mavlink.MAVLINK_MSG_ID_ODOMETRY, 4000)),):
            assert [c.command(cmd, *params).result for _ in range(2)] == [mavlink.MAV_RESULT_ACCEPTED] * 2
        stream(c, 0.3, 0.0)
        for cmd, params in ((mavlink.MAV_CMD_DO_SET_MODE, (29, 6, 0)), (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1, 0))):
            assert [c.command(cmd, *params).result for _ in range(2)] == [mavlink.MAV_RESULT_ACCEPTED] * 2
        rb.stop()


def test_offboard_loss_without_sticks_climbs_in_rtl_and_a_position_switch_is_refused() -> None:
    """Over MAVLink, lockstep: COM_OBL_RC_ACT 0 (Position) with no manual control (COM_RC_IN_MODE 4, as
    the companion's parameter file sets it) falls through to RTL (HEARTBEAT AUTO.RTL, PX4's reason
    in STATUSTEXT), which climbs toward RTL_RETURN_ALT (set to 20 m) before it turns home. Before that,
    a switch to Position mode is refused with PX4's message."""
    def set_int(gcs: Client, name: str, value: int) -> None:
        gcs.mav.param_set_send(1, 1, name.encode(), struct.unpack("<f", struct.pack("<i", value))[0], 6)
        assert gcs.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name) is not None

    with RunningBridge(lockstep=True, frame_hz=250.0) as rb, rb.client() as c:
        c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 4000)
        gcs = rb.client("gcs")
        set_int(gcs, "COM_OBL_RC_ACT", 0)
        gcs.mav.param_set_send(1, 1, b"RTL_RETURN_ALT", 20.0, 9)
        assert gcs.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "RTL_RETURN_ALT") is not None
        gcs.close()
        said: list[str] = []
        ack = c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 3, 0,
                        on_msg=lambda m: said.append(m.text) if m.get_type() == "STATUSTEXT" else None)
        assert ack.result == mavlink.MAV_RESULT_DENIED
        stream(c, 0.5, 0.0, on_msg=lambda m: said.append(m.text) if m.get_type() == "STATUSTEXT" else None)
        assert any("Switching to mode 'Position" in s for s in said)  # 50 characters of it on the wire
        assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 29, 6, 0).result == mavlink.MAV_RESULT_ACCEPTED
        assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0).result == mavlink.MAV_RESULT_ACCEPTED
        stream(c, 1.0, 0.55)  # climb a little, then silence
        rtl = c.wait(lambda m: m.get_type() == "HEARTBEAT" and decode_custom_mode(m.custom_mode) == (4, 5), 20.0)
        assert rtl is not None
        heights = []
        c.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED" and (heights.append(-m.z) or len(heights) > 400), 30.0)
        summary = rb.stop()
    fs = [e for e in summary["mode_changes"] if "offboard signal lost" in e["text"]]
    assert fs and "AUTO_RTL" in fs[0]["text"]
    assert max(heights) > heights[0] + 3.0  # it climbs toward the return altitude
