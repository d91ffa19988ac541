"""The companion flying the SITL over real UDP. Bounded waits; processes always stopped."""

from __future__ import annotations

import json
import math
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import pytest
from mavclient import RunningBridge, mavlink

from companion.control.common import measure
from companion.control.factory import make_controller
from companion.control.gains import CONTROLLERS_DIR
from companion.control.rates import FTC_RATES, RatesCascade
from companion.link.autopilot import AutopilotLink, decode_odometry
from companion.mission import MISSIONS_DIR, load_mission
from companion.service import CompanionService, ServiceConfig
from companion.trajectory import Hover
from companion.vehicle import FIRMWARE_PARAMS, VehicleModel
from sitl.harness.demo import fly


def test_lockstep_flight_completes_and_ftc_beats_pid(tmp_path) -> None:
    ftc = fly("ftc", workdir=tmp_path)
    pid = fly("pid", workdir=tmp_path)
    (tmp_path / "again").mkdir()
    again = fly("ftc", workdir=tmp_path / "again")
    for r in (ftc, pid, again):
        assert r["exit_code"] == 0 and r["phase"] == "done"
        assert r["fault"]["confirmed"]
        assert r["tracking_samples"] > 1500  # 8 s of helix at 250 Hz, every frame answered
        assert r["latency_ms"]["p99"] < 5.0
        assert r["sitl_lockstep_timeouts"] <= 1  # only at the companion's exit
    # lockstep is reproducible: the same flight twice gives the same numbers, to the bit
    assert again["rmse_m"] == ftc["rmse_m"] and again["rho_hat"] == ftc["rho_hat"]
    assert again["alarms"] == ftc["alarms"]
    # a 30 % loss on rotor 1: measured FTC (ftc_rates_tuned, the default since its heading search;
    # ftc_rates_thrust_axis_eso, the default before, 8.1/7.4/15.4) 10.1/6.5/14.0 mm, PID (paper/pid.toml, c1 = 16, with
    # PX4's anti-windup ) 19.2/22.8/89.9 mm (PID sags): ratios 0.53/0.29/0.16
    assert all(f < 0.6 * p for f, p in zip(ftc["rmse_m"], pid["rmse_m"], strict=True))
    assert max(ftc["rmse_m"]) < 0.017  # 14.0 mm measured, +20 %
    # the per-rotor estimator (box_ls_track) finds the faulty rotor from telemetry alone: measured 0.96 s
    # after the onset, final estimate 0.695 (truth 0.70), the others >= 0.99
    for r in (ftc, pid):
        rho = r["rho_hat"]
        assert abs(rho[0] - 0.7) < 0.03 and min(rho[1:]) > 0.97, rho
        assert r["alarms"] and r["alarms"][0]["rotor"] == 1
        assert 0.0 < r["alarms"][0]["t_s"] - r["fault"]["t_s"] < 1.3
    # ftc_rates_tuned gives c1 as a fraction of the rate loop's crossover: derived from the SITL's own
    # MC_*RATE_P/K (0.4, 1: w_L = 28.5 rad/s), 8.0 1/s; and the motor outputs were read as PWM
    events = " ".join(e["event"] for e in ftc["events"])
    assert "rates stage: c1 = 8/8 1/s = 0.280428 x w_L (28.5/28.5 rad/s" in events, events
    assert ftc["motor_outputs"]["map"].startswith("PWM outputs") and ftc["motor_outputs"]["implausible"] == 0


def test_lockstep_with_one_frame_of_lag_is_reproducible_too(tmp_path) -> None:
    """--lockstep-lag 1: the answer to a frame's ODOMETRY acts one frame later, so the companion
    computes while the SITL runs (bench: ~10x real time against ~7x). The SITL still takes the
    companion's messages in at fixed points of its message stream, so runs repeat exactly."""
    runs = []
    for k in range(2):
        (tmp_path / str(k)).mkdir()
        runs.append(fly("ftc", workdir=tmp_path / str(k), lockstep_lag=1))
    a, b = runs
    assert a["exit_code"] == 0 and a["tracking_samples"] > 1500 and a["sitl_lockstep_timeouts"] <= 1
    assert a["rmse_m"] == b["rmse_m"] and a["alarms"] == b["alarms"]
    # the thrust-axis FTC hardly notices the extra 4 ms: measured 10.0/7.1/15.0 mm (lag 0: 10.1/6.5/14.0;
    # ftc_rates_thrust_axis_eso 8.0/7.4/15.5 against 8.1/7.4/15.4; rates/ftc_world_eso.toml's world-frame ESO went from
    # 16.2/13.3/20.5 to 23.1/21.1/41.5)
    assert max(a["rmse_m"]) < 0.018  # 15.0 mm measured, +20 %


def test_torque_path_with_a_rotor_fault_ftc_beats_pid(tmp_path) -> None:
    """The full paper scheme over SET_ACTUATOR_CONTROL_TARGET, 30 % loss on rotor 1 (as make demo)."""
    ftc = fly("ftc", workdir=tmp_path, output="torque")
    pid = fly("pid", workdir=tmp_path, output="torque")
    for r in (ftc, pid):
        assert r["exit_code"] == 0 and r["phase"] == "done" and r["fault"]["confirmed"]
        assert r["output"] == "torque" and r["tracking_samples"] > 1500
    # measured: FTC (ftc_torque_tuned, the torque default : ftc_torque_composite_inertia with the
    # thrust-axis position ESO, through the same searches) 10.8/3.3/11.4 mm (10.9/3.3/11.3 before its
    # gated yaw point); ftc_torque_composite_inertia (its tuned position loop, output limit with the yaw clipped to
    # what the rotors have left, its gated yaw-axis search, and authority schedule) 11.6/6.1/13.9 mm
    # (11.9/5.4/13.3 with its earlier yaw point; 11.7/6.9/15.2 before the yaw-axis search; before the yaw clip
    # 27.8/24.5/38.8: the SITL's PX4 mixer cut the collective for the yaw; before
    # the schedule 26.1/20.7/44.6; before the output limit and its re-tune 30.6/23.2/43.2;
    # before the position tuning 22.6/22.4/55.0; ftc_torque_real_rotors: 19.3/18.9/47.7) against PID
    # 301/461/2433 mm: the paper-gain PID's torque
    # loops are faster than the 30 ms motors (docs/design/control.md 5.2 item 8) and it only just stays
    # airborne (torque/pid_slow_motors.toml, re-tuned for the motors: 30.1/28.2/83.2 mm)
    assert max(ftc["rmse_m"]) < 0.0137, ftc["rmse_m"]  # 11.4 mm measured, +20 %
    assert all(f < 0.5 * p for f, p in zip(ftc["rmse_m"], pid["rmse_m"], strict=True))
    assert ftc["alarms"] and ftc["alarms"][0]["rotor"] == 1


def _service(rb: RunningBridge, **kw) -> CompanionService:
    # a 400 ms watchdog unless a test says otherwise: bridge and service share this process (one
    # GIL), and under the full suite a 100 ms pause of either thread fires the real default
    kw.setdefault("stale_s", 0.4)
    cfg = ServiceConfig(connect=f"udpin:127.0.0.1:{rb.cfg.offboard_remote_port}", timeout_s=30.0, **kw)
    from companion.vehicle import load_vehicle

    return CompanionService(cfg, load_vehicle(), CONTROLLERS_DIR / "rates/ftc_world_eso.toml",
                            load_mission(MISSIONS_DIR / "helix.toml"))


def _start_until_mission(svc: CompanionService) -> tuple[threading.Thread, dict]:
    """Run the service in a thread until it is flying the mission (bounded wait)."""
    out: dict = {}
    th = threading.Thread(target=lambda: out.update(res=svc.run()), daemon=True)
    th.start()
    deadline = time.monotonic() + 20
    while svc.phase != "mission" and time.monotonic() < deadline:
        time.sleep(0.01)
    assert svc.phase == "mission"
    return th, out


def test_refuses_to_arm_without_the_arm_flag() -> None:
    with RunningBridge(lockstep=True, params=[FIRMWARE_PARAMS / "px4" / "companion_offboard.params"]) as rb:
        res = _service(rb, arm=False).run()
        summary = rb.stop()
    assert res.exit_code == 2
    assert any("--arm was not given" in e["event"] for e in res.summary["events"])
    assert not summary["final"]["armed"]


def test_hand_back_on_a_mode_change_by_someone_else() -> None:
    with RunningBridge(lockstep=True, params=[FIRMWARE_PARAMS / "px4" / "companion_offboard.params"]) as rb:
        svc = _service(rb, arm=True)
        th, out = _start_until_mission(svc)
        with rb.client("gcs") as gcs:  # a ground station switches to Hold
            ack = gcs.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 3)
            assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
        th.join(timeout=20)
        assert not th.is_alive()
        rb.stop()
    res = out["res"]
    assert res.exit_code == 4 and svc.phase == "handed_back"
    assert any("handing back" in e["event"] for e in res.summary["events"])
    assert svc.cascade.rho_hat == [1.0, 1.0, 1.0, 1.0]  # estimates reset


def test_watchdog_stops_the_stream_and_the_sitl_fails_safe() -> None:
    with RunningBridge(lockstep=True, params=[FIRMWARE_PARAMS / "px4" / "companion_offboard.params"]) as rb:
        svc = _service(rb, arm=True, resume_s=1.0)
        th, out = _start_until_mission(svc)
        # telemetry stops: the link toward the companion goes dead (the SITL keeps sending into it,
        # so in lockstep it waits for answers that never come, then runs free and fails safe)
        rb.bridge.offboard.remote = ("127.0.0.1", 9)  # the discard port: nobody hears it
        deadline = time.monotonic() + 5
        while svc.phase != "lost" and time.monotonic() < deadline:
            time.sleep(0.005)
        assert svc.phase == "lost"
        th.join(timeout=10)  # telemetry never comes back: the service gives up after resume_s
        assert not th.is_alive()
        res = out["res"]
        assert res.exit_code == 3 and res.summary["watchdog_stops"] == 1
        assert any("did not come back" in e["event"] for e in res.summary["events"])
        # the SITL waits out its lockstep bound without answers, then runs free to its failsafe
        deadline = time.monotonic() + 5
        while not any(e.kind == "failsafe" for e in rb.bridge.core.events) and time.monotonic() < deadline:
            time.sleep(0.05)
        summary = rb.stop()
    assert any("offboard signal lost" in e["text"] for e in summary["failsafes"])
    assert summary["setpoints"] <= res.summary["setpoints_sent"]  # nothing sent after the watchdog


def test_takes_over_a_vehicle_already_in_the_air_and_flies_the_mission_from_there(tmp_path) -> None:
    from companion.vehicle import load_vehicle

    short = tmp_path / "short.toml"  # the first flight hands back in Hold (a pilot's vehicle in the air)
    short.write_text("[mission]\nname = \"short\"\ntakeoff_altitude_m = 1.0\ntakeoff_s = 2.0\n"
                     "hover_before_s = 0.5\nhover_after_s = 0.5\nend = \"handback\"\n"
                     "[helix]\nradius_m = 0.3\nomega_rad_s = 2.0\nclimb_m_s = 0.0\nduration_s = 2.0\nramp_s = 1.0\n")
    with RunningBridge(lockstep=True, lockstep_timeout_s=0.5,
                       params=[FIRMWARE_PARAMS / "px4" / "companion_offboard.params"]) as rb:
        def service(mission, arm: bool) -> CompanionService:
            cfg = ServiceConfig(connect=f"udpin:127.0.0.1:{rb.cfg.offboard_remote_port}", timeout_s=60.0, arm=arm,
                                stale_s=1.0)
            return CompanionService(cfg, load_vehicle(), CONTROLLERS_DIR / "rates/ftc_world_eso.toml",
                                    load_mission(mission))

        first = service(short, arm=True).run()
        assert first.exit_code == 0 and rb.bridge.core.armed and not rb.bridge.core.land.landed
        z_hold = rb.bridge.state.position_m[2]
        second = service(MISSIONS_DIR / "helix.toml", arm=False)  # no --arm: it must not need to arm
        res = second.run()
        summary = rb.stop()
    ev = [e["event"] for e in res.summary["events"]]
    assert res.exit_code == 0 and res.summary["phase"] == "done", ev
    assert any(e.startswith("airborne at take-over") for e in ev), ev
    assert not any("lift-off" in e or "arm requested" in e for e in ev)  # no open-loop ramp mid-air
    # measured 11.3/7.3/13.9 mm; bound +22 %
    assert res.summary["tracking_samples"] > 1500 and max(res.summary["rmse_m"]) < 0.017
    assert z_hold > 0.8  # it was hovering when the second service started
    assert any("AUTO_LAND" in e["text"] for e in summary["mode_changes"][-2:])


def test_after_a_link_loss_the_service_resumes_through_the_state_machine() -> None:
    with RunningBridge(lockstep=True, params=[FIRMWARE_PARAMS / "px4" / "companion_offboard.params"]) as rb:
        svc = _service(rb, arm=True, resume_s=5.0)
        th, out = _start_until_mission(svc)
        remote = rb.bridge.offboard.remote
        rb.bridge.offboard.remote = ("127.0.0.1", 9)  # the link drops ...
        deadline = time.monotonic() + 5
        while svc.phase != "lost" and time.monotonic() < deadline:
            time.sleep(0.005)
        assert svc.phase == "lost"
        n_lost = rb.bridge.setpoints
        deadline = time.monotonic() + 5  # down until the SITL has failed safe
        while not any(e.kind == "failsafe" for e in rb.bridge.core.events) and time.monotonic() < deadline:
            time.sleep(0.02)
        assert rb.bridge.setpoints == n_lost  # silent while lost: no stale setpoint resent
        rb.bridge.offboard.remote = remote  # ... and comes back
        th.join(timeout=30)
        assert not th.is_alive()
        summary = rb.stop()
    res = out["res"]
    ev = [e["event"] for e in res.summary["events"]]
    assert res.exit_code == 0 and res.summary["phase"] == "done", ev
    assert res.summary["watchdog_stops"] == 1
    i_lost = next(i for i, e in enumerate(ev) if e.startswith("watchdog"))
    i_back = next(i for i, e in enumerate(ev) if e.startswith("telemetry back"))
    i_hold = next(i for i, e in enumerate(ev) if e.startswith("airborne: holding"))
    assert i_lost < i_back < i_hold
    assert not any("handing back" in e for e in ev)  # the failsafe's mode change was expected
    # the autopilot failed safe, then took OFFBOARD back once setpoints flowed; the flight ended in
    # AUTO.LAND, never on the ground in between (no zero-thrust prestream to an armed vehicle)
    assert any("offboard signal lost" in e["text"] for e in summary["failsafes"])
    modes = [e["text"] for e in summary["mode_changes"]]
    assert any("-> OFFBOARD (offboard signal regained)" in m for m in modes), modes
    assert any("AUTO_LAND" in m for m in modes[-2:]), modes


def test_non_finite_telemetry_never_produces_a_setpoint(vehicle: VehicleModel) -> None:
    m = SimpleNamespace(x=0.0, y=0.0, z=-1.0, vx=math.nan, vy=0.0, vz=0.0, rollspeed=0.0, pitchspeed=0.0, yawspeed=0.0,
                        q=[1.0, 0.0, 0.0, 0.0], child_frame_id=12, time_usec=1000)
    assert decode_odometry(m) is None
    m.vx, m.q = 0.0, [0.0, 0.0, 0.0, 0.0]
    assert decode_odometry(m) is None  # degenerate quaternion
    m.q, m.quality = [1.0, 0.0, 0.0, 0.0], -1
    assert decode_odometry(m) is None  # the autopilot says its estimate failed
    m.quality = 100
    assert decode_odometry(m) is not None
    casc = RatesCascade(make_controller(CONTROLLERS_DIR / "rates/ftc_world_eso.toml", vehicle), vehicle, FTC_RATES)
    bad = measure(0.0, (0.0, 0.0, math.inf), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert casc.step(bad, Hover()(0.0), 4e-3) is None
    good = measure(0.0, (0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    out = casc.step(good, Hover((0.0, 0.0, 1.2))(0.0), 4e-3)
    assert out is not None and 0.0 <= out.thrust_norm <= 1.0
    assert all(abs(w) <= math.radians(220) for w in out.body_rates_rad_s)
    link = AutopilotLink("udpout:127.0.0.1:9")
    try:
        with pytest.raises(ValueError, match="non-finite"):
            link.send_rates(0.0, (math.nan, 0.0, 0.0), 0.5)
        with pytest.raises(ValueError):
            link.send_rates(0.0, (0.0, 0.0, 0.0), 1.5)
        assert link.sent == 0
    finally:
        link.close()


def test_signing_on_both_ends_and_the_companion_tlog(tmp_path) -> None:
    import os

    from pymavlink import mavutil

    key = tmp_path / "key.bin"
    key.write_bytes(os.urandom(32))
    tlog = tmp_path / "companion.tlog"
    with RunningBridge(lockstep=True, signing_key=key,
                       params=[FIRMWARE_PARAMS / "px4" / "companion_offboard.params"]) as rb:
        svc = _service(rb, arm=True, signing_key=key, tlog=tlog)
        th, _ = _start_until_mission(svc)  # OFFBOARD and arming went through signed
        svc.cfg.timeout_s = 0.0  # enough: stop the service
        th.join(timeout=10)
        summary = rb.stop()
    assert summary["setpoints"] > 250 and summary["rejected_signing"] == 0
    assert key.with_name("key.bin.timestamp").exists()  # persisted for the next start
    log = mavutil.mavlink_connection(str(tlog))
    seen = set()
    while (m := log.recv_match()) is not None:
        seen.add(m.get_type())
    assert {"SET_ATTITUDE_TARGET", "ODOMETRY", "COMMAND_LONG", "HEARTBEAT"} <= seen  # both directions


def test_torque_output_path_flies_the_mission_through_the_sitls_torque_input() -> None:
    import struct

    from companion.vehicle import load_vehicle

    # the demo's bounds (0.5 s lockstep wait, 1 s watchdog): bridge and service share this process,
    # and on a loaded machine a 50 ms lockstep bound is sometimes exceeded; a frame then runs on the
    # previous torques (seen once: 80/67/304 mm)
    with RunningBridge(lockstep=True, lockstep_timeout_s=0.5,
                       params=[FIRMWARE_PARAMS / "px4" / "companion_offboard.params"]) as rb:
        with rb.client("gcs") as gcs:
            gcs.mav.param_set_send(1, 1, b"SIM_TORQUE_EN", struct.unpack("<f", struct.pack("<i", 1))[0], 6)
            assert gcs.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "SIM_TORQUE_EN") is not None
        cfg = ServiceConfig(connect=f"udpin:127.0.0.1:{rb.cfg.offboard_remote_port}", timeout_s=60.0, arm=True,
                            output="torque", stale_s=1.0)
        svc = CompanionService(cfg, load_vehicle(), CONTROLLERS_DIR / "torque/ftc_real_rotors.toml",
                               load_mission(MISSIONS_DIR / "helix.toml"))
        res = svc.run()
        summary = rb.stop()
    assert res.exit_code == 0 and svc.phase == "done"
    assert summary["setpoints"] > 3000 and summary["invalid_setpoints"] == 0
    assert any("PX4 >= 1.14 removed" in e["event"] for e in res.summary["events"])
    # it flew the mission through torques: no fault, torque/ftc_real_rotors.toml measured 11.3/7.7/15.6 mm;
    # paper/ftc_tuned.toml's 4x ESO gave 288/429/2383 mm with the 30 ms motors
    assert res.summary["tracking_samples"] > 1500
    assert max(res.summary["rmse_m"]) < 0.019, res.summary["rmse_m"]  # 15.6 mm measured, +22 %
    assert any("AUTO_LAND" in e["text"] for e in summary["mode_changes"])  # handed over to land


def test_params_push_verifies_echoes_and_diff_reports(tmp_path) -> None:
    from companion.params import ParamFileError, diff, push, read_param_file

    with RunningBridge(lockstep=False) as rb:
        url = f"udpin:127.0.0.1:{rb.cfg.gcs_remote_port}"
        assert diff(FIRMWARE_PARAMS / "px4" / "companion_offboard.params", url)  # defaults differ
        ok, bad = push(FIRMWARE_PARAMS / "px4" / "companion_offboard.params", url)
        assert len(ok) == len(read_param_file(FIRMWARE_PARAMS / "px4" / "companion_offboard.params")) and not bad
        assert rb.bridge.params.get("MC_ROLLRATE_P") == pytest.approx(0.4)
        assert rb.bridge.params.get("COM_OBL_RC_ACT") == 4  # INT32 byte-wise, as PX4
        assert diff(FIRMWARE_PARAMS / "px4" / "companion_offboard.params", url) == []
        parm = tmp_path / "x.parm"
        parm.write_text("# MAVProxy style\nCOM_OF_LOSS_T    2.0\nNOT_A_PARAM 1\nMC_ROLLRATE_P,0.9\n")
        ok, bad = push(parm, url, timeout=1.0)
        assert ok == ["COM_OF_LOSS_T"]
        assert any("NOT_A_PARAM" in b and "no echo" in b for b in bad)
        assert any("MC_ROLLRATE_P" in b and "kept 0.4" in b for b in bad)  # out of range: refused
    # failure injection: set on the bundled SITL (its AUTOPILOT_VERSION says so), refused elsewhere
    # unless asked for
    inject = FIRMWARE_PARAMS / "px4" / "sitl_failure_injection.params"
    with RunningBridge(lockstep=False) as rb:
        url = f"udpin:127.0.0.1:{rb.cfg.gcs_remote_port}"
        assert push(inject, url) == (["SYS_FAILURE_EN"], [])
        assert rb.bridge.params.get("SYS_FAILURE_EN") == 1
    with RunningBridge(lockstep=False) as rb, pytest.MonkeyPatch.context() as mp:
        import companion.params as cp

        mp.setattr(cp, "is_bundled_sitl", lambda conn, timeout=2.0: False)  # as a real vehicle answers
        url = f"udpin:127.0.0.1:{rb.cfg.gcs_remote_port}"
        ok, bad = push(inject, url)
        assert ok == [] and "enables failure injection" in bad[0] and rb.bridge.params.get("SYS_FAILURE_EN") == 0
        assert push(inject, url, allow_failure_injection=True) == (["SYS_FAILURE_EN"], [])
    bad_file = tmp_path / "bad.params"
    bad_file.write_text("1\t1\tCOM_OF_LOSS_T\tfast\t9\n")
    with pytest.raises(ParamFileError, match=r"bad\.params:1: COM_OF_LOSS_T"):
        read_param_file(bad_file)


def test_the_same_flight_runs_in_real_time() -> None:
    """sitl run --realtime (here x2) as its own process: the companion runs on the autopilot's clock
    either way. (With the SITL as a thread of this process the two shared one GIL, and under the full
    suite one flight tracked at 169 mm.)"""
    import subprocess
    import sys

    from companion.link.ports import free_udp_ports
    from companion.vehicle import load_vehicle
    from sitl.processes import stop_all

    ob, ob_remote, gcs, gcs_remote = free_udp_ports(4)
    sitl = subprocess.Popen([sys.executable, "-m", "sitl.cli", "run", "--realtime", "--speed", "2", "--duration", "80",
                             "--params", str(FIRMWARE_PARAMS / "px4" / "companion_offboard.params"),
                             "--offboard-port", str(ob), "--offboard-remote-port", str(ob_remote),
                             "--gcs-port", str(gcs), "--gcs-remote-port", str(gcs_remote)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        cfg = ServiceConfig(connect=f"udpin:127.0.0.1:{ob_remote}", timeout_s=40.0, arm=True, stale_s=0.4)
        t0 = time.monotonic()
        res = CompanionService(cfg, load_vehicle(), CONTROLLERS_DIR / "rates/ftc_world_eso.toml",
                               load_mission(MISSIONS_DIR / "helix.toml")).run()
        wall = time.monotonic() - t0
    finally:
        stop_all([sitl])
    assert res.exit_code == 0 and res.summary["phase"] == "done"
    assert res.summary["tracking_samples"] > 1500
    # no fault: measured 11.4/6.0/13.65 mm (twice, idle machine); bound +47 % for the wall clock on a
    # shared machine
    assert max(res.summary["rmse_m"]) < 0.020, res.summary["rmse_m"]
    assert 0.0 < res.summary["timesync"]["rtt_ms_median"] < 50.0  # TIMESYNC answered on loopback
    assert 6.0 < wall < 25.0  # ~19 s of mission at 2x, not lockstep speed


def test_the_helix_flies_at_a_100_hz_control_rate() -> None:
    """--rate 100 (what a 921600-baud UART carries, docs/guide/px4.md): the command filter sub-steps, so
    the FTC flies the same helix (measured 16.1/11.9/14.4 mm; a single Euler step at wf*dt = 2 did
    not fly it: 271/456/2433 mm)."""
    from companion.vehicle import load_vehicle

    with RunningBridge(lockstep=True, lockstep_timeout_s=0.5,
                       params=[FIRMWARE_PARAMS / "px4" / "companion_offboard.params"]) as rb:
        cfg = ServiceConfig(connect=f"udpin:127.0.0.1:{rb.cfg.offboard_remote_port}", timeout_s=60.0, arm=True,
                            stale_s=1.0, control_hz=100.0)
        res = CompanionService(cfg, load_vehicle(), CONTROLLERS_DIR / "rates/ftc_world_eso.toml",
                               load_mission(MISSIONS_DIR / "helix.toml")).run()
        rb.stop()
    assert res.exit_code == 0 and res.summary["phase"] == "done"
    assert 90.0 <= res.summary["stream_rates_hz"]["ODOMETRY"] <= 110.0
    assert res.summary["tracking_samples"] > 700 and max(res.summary["rmse_m"]) < 0.020  # 16.1 mm, +24 %


def test_the_torque_path_refuses_a_slow_control_rate(vehicle: VehicleModel) -> None:
    # measured: 200 Hz flies 98/74/407 mm and 100 Hz falls, so below 250 Hz it says so and stops
    cfg = ServiceConfig(connect="udpout:127.0.0.1:9", output="torque", control_hz=100.0, timeout_s=2.0)
    res = CompanionService(cfg, vehicle, CONTROLLERS_DIR / "torque/ftc_real_rotors.toml",
                           load_mission(MISSIONS_DIR / "helix.toml")).run()
    assert res.exit_code == 2
    assert any("--output torque needs --rate 250" in e["event"] for e in res.summary["events"])


def test_a_waypoint_mission_flies_end_to_end() -> None:
    from companion.vehicle import load_vehicle

    # the demo's bounds (0.5 s lockstep wait, 1 s watchdog): bridge and service share this process,
    # and on a loaded machine a 100 ms pause of either thread fired the watchdog (seen once)
    with RunningBridge(lockstep=True, lockstep_timeout_s=0.5,
                       params=[FIRMWARE_PARAMS / "px4" / "companion_offboard.params"]) as rb:
        cfg = ServiceConfig(connect=f"udpin:127.0.0.1:{rb.cfg.offboard_remote_port}", timeout_s=60.0, arm=True,
                            stale_s=1.0)
        res = CompanionService(cfg, load_vehicle(), CONTROLLERS_DIR / "rates/ftc_world_eso.toml",
                               load_mission(MISSIONS_DIR / "square.toml")).run()
        rb.stop()
    assert res.exit_code == 0 and res.summary["mission"] == "square"
    # measured 10.5/0.2/9.2 mm; bound +24 %
    assert max(res.summary["rmse_m"]) < 0.013 and res.summary["tracking_samples"] > 3000


def _fake_autopilot(port_companion: int, port_self: int, stop: threading.Event, autopilot: int) -> None:
    """A scripted autopilot that is neither PX4 nor ArduPilot: HEARTBEAT with ``autopilot`` and the
    pose ArduPilot streams, answering every command (the ArduPilot personality cannot be another type)."""
    from sitl.mavlink_io import UdpLink

    link = UdpLink("fake_ap", ("127.0.0.1", port_self), ("127.0.0.1", port_companion), 1, 1)
    t = 0.0

    def handle(m) -> None:
        if m.get_type() == "PARAM_REQUEST_READ" and m.param_id == "GUID_OPTIONS":
            link.mav.param_value_send(b"GUID_OPTIONS", 8.0, 9, 1, 0)
        elif m.get_type() == "COMMAND_LONG":
            link.mav.command_ack_send(m.command, mavlink.MAV_RESULT_ACCEPTED)

    try:
        while not stop.is_set():
            link.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, autopilot, 1, 0, 3)
            for _ in range(25):
                ms = int(t * 1e3)
                link.mav.local_position_ned_send(ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
                link.mav.attitude_quaternion_send(ms, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
                t += 0.004
                link.poll(handle)
                time.sleep(0.004)
    finally:
        link.close()


def _fly_against_ardupilot(guid_options: float, arm: bool, timeout_s: float, profile: str = "auto",
                           extra_params: str = "") -> tuple:
    """The service against the SITL's ArduPilot personality on the wall clock (sitl/bridge/personality.py);
    returns its result and every message the personality got. ``extra_params``: .parm lines on top of
    companion_guided.parm and sitl_no_rc.parm."""
    import tempfile

    from companion.vehicle import FIRMWARE_PARAMS, load_vehicle

    ap = FIRMWARE_PARAMS / "ardupilot"
    over = Path(tempfile.mkdtemp(prefix="am_ap_")) / "test.parm"
    over.write_text(f"GUID_OPTIONS {guid_options:g}\n{extra_params}")
    seen: list = []
    with RunningBridge(autopilot="ardupilot", lockstep=False,
                       params=[ap / "companion_guided.parm", ap / "sitl_no_rc.parm", over]) as rb:
        handle = rb.bridge.handle

        def record(link, m) -> None:
            if link is rb.bridge.offboard:
                seen.append(m)
            handle(link, m)

        rb.bridge.handle = record  # type: ignore[method-assign]
        cfg = ServiceConfig(connect=f"udpin:127.0.0.1:{rb.cfg.offboard_remote_port}", timeout_s=timeout_s, arm=arm,
                            profile=profile)
        res = CompanionService(cfg, load_vehicle(), CONTROLLERS_DIR / "rates/ftc_world_eso.toml",
                               load_mission(MISSIONS_DIR / "helix.toml")).run()
    return res, seen


@pytest.mark.parametrize("guid_options, expect", [(0.0, "refuse"), (8.0, "guided_nogps")])
def test_ardupilot_profile_checks_guid_options_and_asks_for_guided_nogps(guid_options: float, expect: str) -> None:
    res, seen = _fly_against_ardupilot(guid_options, arm=False, timeout_s=4.0)
    events = " ".join(e["event"] for e in res.summary["events"])
    assert "ArduPilot autopilot detected" in events
    modes = [m for m in seen if m.get_type() == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_DO_SET_MODE]
    if expect == "refuse":
        assert res.exit_code == 2 and "GUID_OPTIONS bit 3" in events and not modes
    else:
        assert modes and int(modes[0].param2) == 20  # GUIDED_NOGPS
        rates = [m for m in seen if m.get_type() == "SET_ATTITUDE_TARGET"]
        assert rates and all(m.type_mask == 128 for m in rates)  # all three rates present
        # the setpoints answer the pose ArduPilot sends (LOCAL_POSITION_NED + ATTITUDE_QUATERNION), and
        # only streams ArduPilot has are asked for
        asked = {int(m.param1) for m in seen if m.get_type() == "COMMAND_LONG"
                 and m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL and m.param2 > 0}
        # ... and ATTITUDE_TARGET, the target ArduPilot holds the rates sent to (control/autopilot_target.py)
        assert asked == {mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
                         mavlink.MAVLINK_MSG_ID_HIGHRES_IMU, mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,
                         mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET}, asked
        assert res.summary["samples"]["ATTITUDE_QUATERNION"]["taken"] > 100
        # the estimator reads SERVO_OUTPUT_RAW through ArduPilot's own motor parameters (servo_outputs.py)
        mo = res.summary["motor_outputs"]
        assert mo["map"].startswith("ArduPilot SERVO_OUTPUT_RAW: motor 1 on SERVO1") and mo["samples"] > 100, mo
        assert mo["last_signals"] == [0.0, 0.0, 0.0, 0.0]  # MOT_PWM_MIN while disarmed: no thrust


def test_raw_imu_is_read_in_highres_imu_units() -> None:
    from types import SimpleNamespace

    from companion.link.autopilot import decode_raw_imu

    s = decode_raw_imu(SimpleNamespace(time_usec=7, xacc=1000, yacc=-500, zacc=0, xgyro=1000, ygyro=0, zgyro=-250))
    assert s.xacc == pytest.approx(9.80665) and s.yacc == pytest.approx(-4.903325) and s.xgyro == 1.0
    assert s.zgyro == -0.25 and s.time_usec == 7


def test_an_unknown_autopilot_is_refused_unless_the_profile_is_given() -> None:
    from mavclient import free_udp_ports

    from companion.vehicle import load_vehicle

    generic = mavlink.MAV_AUTOPILOT_GENERIC
    for profile in ("auto", "ardupilot"):
        p_comp, p_ap = free_udp_ports(2)
        stop = threading.Event()
        th = threading.Thread(target=_fake_autopilot, args=(p_comp, p_ap, stop, generic), daemon=True)
        th.start()
        try:
            cfg = ServiceConfig(connect=f"udpin:127.0.0.1:{p_comp}", timeout_s=4.0, arm=False, profile=profile)
            res = CompanionService(cfg, load_vehicle(), CONTROLLERS_DIR / "rates/ftc_world_eso.toml",
                                   load_mission(MISSIONS_DIR / "helix.toml")).run()
        finally:
            stop.set()
            th.join(timeout=5)
        events = " ".join(e["event"] for e in res.summary["events"])
        if profile == "auto":
            assert res.exit_code == 1 and "neither PX4 nor ArduPilot" in events and "--profile" in events
        else:
            assert "ArduPilot autopilot (--profile)" in events and res.summary["profile"] == "ardupilot"


def test_stops_when_the_pose_arrives_far_below_the_requested_rate() -> None:
    # an ArduCopter whose main loop runs at 63 Hz caps every stream at 0.8 x 63 = 50.4 Hz (GCS_Common.cpp)
    res, seen = _fly_against_ardupilot(8.0, arm=True, timeout_s=10.0, extra_params="SCHED_LOOP_RATE 63\n")
    events = " ".join(e["event"] for e in res.summary["events"])
    import re

    # the rate is measured on the wall clock here (sitl run --realtime): 50.4 Hz give or take the machine
    pose = re.search(r"LOCAL_POSITION_NED arrives at ([0-9.]+) Hz of the 250 Hz requested: stopping", events)
    imu = re.search(r"HIGHRES_IMU arrives at ([0-9.]+) Hz", events)  # the estimator's inputs are checked too
    assert res.exit_code == 1 and pose is not None and imu is not None, events
    assert 45.0 < float(pose.group(1)) < 56.0 and 45.0 < float(imu.group(1)) < 56.0
    assert not any(m.get_type() == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_DO_SET_MODE for m in seen)


def test_refuses_when_px4_would_ignore_setpoints() -> None:
    import struct

    with RunningBridge(lockstep=True) as rb:
        with rb.client("gcs") as gcs:
            gcs.mav.param_set_send(1, 1, b"MAV_FWDEXTSP", struct.unpack("<f", struct.pack("<i", 0))[0], 6)
            assert gcs.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "MAV_FWDEXTSP") is not None
        res = _service(rb, arm=True).run()
        summary = rb.stop()
    assert res.exit_code == 2
    assert any("MAV_FWDEXTSP = 0" in e["event"] for e in res.summary["events"])
    assert not summary["final"]["armed"]


def test_sigterm_in_flight_lands_and_exits_0_with_the_summary_and_tlog_readable(tmp_path) -> None:
    """What a systemd stop of the companion service does."""
    import signal
    import subprocess
    import sys

    from pymavlink import mavutil

    from companion.link.ports import free_udp_ports

    ob, ob_remote, gcs, gcs_remote = free_udp_ports(4)
    sitl = subprocess.Popen([sys.executable, "-m", "sitl.cli", "run", "--lockstep", "--lockstep-timeout", "0.5",
                             "--duration", "60", "--params", str(FIRMWARE_PARAMS / "px4" / "companion_offboard.params"),
                             "--offboard-port", str(ob), "--offboard-remote-port", str(ob_remote),
                             "--gcs-port", str(gcs), "--gcs-remote-port", str(gcs_remote)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    summary, tlog = tmp_path / "s.json", tmp_path / "c.tlog"
    comp = subprocess.Popen([sys.executable, "-m", "companion.cli", "run", "--arm", "--connect",
                             f"udpin:127.0.0.1:{ob_remote}", "--stale-ms", "1000", "--timeout", "60",
                             "--summary-json", str(summary), "--tlog", str(tlog)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        assert comp.stderr is not None
        for line in comp.stderr:
            if "airborne: take-off" in line:
                comp.send_signal(signal.SIGTERM)
                break
        comp.stderr.read()
        assert comp.wait(timeout=30) == 0
    finally:
        for p in (comp, sitl):
            if p.poll() is None:
                p.kill()
                p.wait(timeout=10)
    s = json.loads(summary.read_text())
    events = [e["event"] for e in s["events"]]
    assert s["exit_code"] == 0 and s["phase"] == "done", events
    assert "SIGTERM: asking the autopilot to land, then exiting" in events
    assert events[-1] == "handed to the autopilot: done" and not (tmp_path / "s.json.tmp").exists()
    log = mavutil.mavlink_connection(str(tlog))
    n = 0
    while log.recv_match() is not None:
        n += 1
    assert n > 1000  # every record whole: mavlogdump-style replay reads them all
