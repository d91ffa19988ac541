"""``sitl relay`` and the command client through it: with the first transmission
of every command lost, the companion still flies the mission and hands back (the table:
before the command client it stopped before take-off)."""

from __future__ import annotations

import threading
from typing import Any

import pytest
from mavclient import RunningBridge, free_udp_ports

from companion.control.gains import CONTROLLERS_DIR
from companion.mission import MISSIONS_DIR, load_mission
from companion.service import CompanionService, ServiceConfig
from companion.vehicle import load_vehicle
from sitl.mavlink_io import mavlink
from sitl.relay import Impairment, RelayConfig, command_key, run_relay


def _command_frame(confirmation: int, seq: int = 0) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    mav.seq = seq
    msg = mavlink.MAVLink_command_long_message(1, 1, 400, confirmation, 1, 0, 0, 0, 0, 0, 0)
    return bytes(msg.pack(mav))


def test_impairment_is_seeded_and_drops_only_a_commands_first_transmission() -> None:
    cfg = RelayConfig(0, ("127.0.0.1", 1), loss=0.3, dup=0.2, jitter_ms=5.0, drop_first_command=False, seed=4)
    a, b = Impairment(cfg), Impairment(cfg)
    data = [bytes([0xFD, 9, 0, 0, i % 256, 1, 1, 0, 0, 0]) + bytes(9) for i in range(500)]
    assert [a.delays_s(d) for d in data] == [b.delays_s(d) for d in data]  # the same seed, the same link
    assert 0.2 < a.counts["dropped"] / 500 < 0.4 and 0.1 < a.counts["duplicated"] / 350 < 0.3
    first = Impairment(RelayConfig(0, ("127.0.0.1", 1), drop_first_command=True))
    assert command_key(_command_frame(0)) == command_key(_command_frame(1, seq=7))  # confirmation skipped
    assert first.delays_s(_command_frame(0)) == []  # first transmission: dropped
    assert first.delays_s(_command_frame(1, seq=1)) == [0.0]  # the resend passes
    assert first.counts["commands_dropped"] == 1
    # a parameter read and a parameter set: the first transmission of each, not a resend
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)

    def frame(msg: Any, seq: int) -> bytes:
        mav.seq = seq
        return bytes(msg.pack(mav))

    read = [frame(mavlink.MAVLink_param_request_read_message(1, 1, b"MC_ROLLRATE_P", -1), s) for s in (1, 2)]
    put = [frame(mavlink.MAVLink_param_set_message(1, 1, b"COM_OF_LOSS_T", 2.0, 9), s) for s in (3, 4)]
    assert read[0] != read[1] and command_key(read[0]) == command_key(read[1])  # (the sequence differs)
    assert [first.delays_s(d) for d in (*read, *put)] == [[], [0.0], [], [0.0]]
    assert first.counts["commands_dropped"] == 1 and first.counts["params_dropped"] == 2


def _fly_through_relay(stale_s: float, bridge: dict, **impair: object) -> tuple[Any, dict]:  # type: ignore[type-arg]
    """The companion (ftc_rates_thrust_axis_eso, helix, --arm) against an in-thread SITL through sitl relay; returns
    the service's result and the relay's counts. Every wait is bounded and everything is stopped."""
    p_comp, = free_udp_ports(1)
    counts: dict = {}  # type: ignore[type-arg]
    stop = threading.Event()
    with RunningBridge(**bridge) as rb:
        relay_cfg = RelayConfig(rb.cfg.offboard_remote_port, ("127.0.0.1", p_comp), duration_s=80.0,
                                **impair)  # type: ignore[arg-type]
        th = threading.Thread(target=lambda: counts.update(run_relay(relay_cfg, stop.is_set)), daemon=True)
        th.start()
        try:
            cfg = ServiceConfig(connect=f"udpin:127.0.0.1:{p_comp}", timeout_s=80.0, arm=True, stale_s=stale_s)
            res = CompanionService(cfg, load_vehicle(), CONTROLLERS_DIR / "rates/ftc_thrust_axis_eso.toml",
                                   load_mission(MISSIONS_DIR / "helix.toml")).run()
        finally:
            rb.stop()
            stop.set()
            th.join(timeout=10)
    assert not th.is_alive()
    return res, counts


def test_the_companion_flies_and_hands_back_with_every_commands_and_param_reads_first_transmission_lost() -> None:
    res, counts = _fly_through_relay(1.0, {"lockstep": True}, drop_first_command=True)
    s = res.summary
    assert res.exit_code == 0 and s["phase"] == "done", [e["event"] for e in s["events"]]
    # every distinct command lost once and resent: the AUTOPILOT_VERSION request, 6 stream intervals,
    # OFFBOARD, arm, AUTO.LAND
    assert counts["to_client"]["commands_dropped"] == 10
    assert s["commands"]["resends"] >= counts["to_client"]["commands_dropped"] and s["commands"]["timeouts"] == 0
    # and every parameter read lost once (the parameters the run reads at start) and read again
    from companion.link.motor_outputs import motor_output_param_names

    lost = counts["to_client"]["params_dropped"]
    # MAV_FWDEXTSP, MC_*RATE_MAX (3), MC_*RATE_P/K (6) and the motor output map
    assert lost == 10 + len(motor_output_param_names()) and s["params"]["resends"] >= lost, (lost, s["params"])
    # no fault: measured 10.9/4.2/10.8 mm (11.0/3.9/10.6 through sitl linktable); bound +28 %
    assert s["stream_rates_hz"]["ODOMETRY"] > 200 and max(s["rmse_m"]) < 0.014


def test_sample_streams_drop_reordered_and_duplicated_samples_and_bound_dt() -> None:
    from companion.link.streams import LinkDelay, SampleStream, bounded_dt

    s = SampleStream("ODOMETRY")
    assert [s.accept(t) for t in (4000, 8000, 8000, 6000, 12000)] == [True, True, False, False, True]
    assert (s.taken, s.duplicate, s.stale) == (3, 1, 1)
    assert bounded_dt(0.012, None, 0.004, 0.05) == 0.004
    assert bounded_dt(0.3, 0.012, 0.004, 0.05) == 0.05  # a gap is not one long step
    d = LinkDelay()
    for k in range(100):
        d.note(k * 0.004, k * 0.004 - 10.0 + 0.002 + (0.01 if k % 10 == 0 else 0.0), 10.0)
    out = d.summary()
    assert out["age_ms_p50"] == 2.0 and out["age_ms_p99"] == 12.0 and out["jitter_ms"] == 10.0


def test_reordering_and_duplicating_link_neither_spoils_tracking_nor_raises_an_alarm() -> None:
    """The table: delay uniform 0-20 ms (reordering) gave 75/115/129 mm and a false alarm on
    rotor 1. Now reordered and duplicated samples are dropped by time and counted, and dt comes from
    the sample times. Measured (wall-clock SITL, 5 % duplicates): 12.8/7.8/12.4 mm, no alarm, about 40 %
    of the samples arrive out of order, sample age p50 3.5 ms, p99 17.8 ms."""
    from companion.vehicle import FIRMWARE_PARAMS

    res, counts = _fly_through_relay(0.5, {"lockstep": False, "params": [FIRMWARE_PARAMS / "px4" /
                                                                         "companion_offboard.params"]},
                                     jitter_ms=20.0, dup=0.05, seed=1)
    s = res.summary
    assert res.exit_code == 0 and s["alarms"] == [], s["alarms"]
    # a wall-clock flight on a shared machine: bound at twice the measured worst axis
    assert max(s["rmse_m"]) < 0.017, s["rmse_m"]  # 12.8 mm measured (wall clock), +33 %
    odo = s["samples"]["ODOMETRY"]
    assert odo["stale"] > 0.2 * odo["taken"] and odo["duplicate"] > 0
    assert s["odometry_delay"]["jitter_ms"] > 5.0 and counts["to_forward"]["duplicated"] > 0


def test_linktable_rows_hold_their_targets_and_the_verdict_needs_exit_done_no_alarm_and_ratio() -> None:
    from sitl.harness.linktable import ROWS, row_verdict

    targets = {r.name: r.max_ratio for r in ROWS}
    assert targets["10 % loss both ways"] == 1.3 and targets["30 % loss both ways"] == 2.0
    assert targets["delay uniform 0-20 ms (reordering)"] == 3.0 and targets["10 % duplicates"] == 1.3
    row = next(r for r in ROWS if r.name == "30 % loss both ways")
    good = {"exit_code": 0, "phase": "done", "alarms": [], "rmse_m": [0.02, 0.01, 0.01]}
    assert row_verdict(row, good, [0.011, 0.005, 0.01]) == (pytest.approx(2.0), True)
    assert not row_verdict(row, good, [0.009, 0.005, 0.01])[1]  # x at 2.2x
    assert not row_verdict(row, {**good, "alarms": [{"rotor": 1}]}, [0.011, 0.005, 0.01])[1]
    assert not row_verdict(row, {**good, "exit_code": 3}, [0.011, 0.005, 0.01])[1]
    restart = next(r for r in ROWS if r.restart and r.max_ratio is not None)
    assert not row_verdict(restart, good, [0.02, 0.01, 0.01])[1]  # not taken over: a new take-off
    assert row_verdict(restart, {**good, "took_over": True}, [0.02, 0.01, 0.01])[1]
