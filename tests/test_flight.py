"""The flight state machine (companion/flight.py), every transition, without a link."""

from __future__ import annotations

import dataclasses

import pytest

from companion import flight as fl
from companion.mission import MISSIONS_DIR, MissionPlan, load_mission

HOVER = 0.4
GROUND = (0.0, 0.0, 0.0)
HELIX = load_mission(MISSIONS_DIR / "helix.toml")


def machine(arm: bool = True, resume_s: float = 10.0, mission=HELIX, heartbeat: bool = True) -> fl.FlightMachine:
    """A machine that has seen the autopilot's first HEARTBEAT (disarmed, not offboard) unless not
    ``heartbeat``."""
    m = fl.FlightMachine(mission, arm_allowed=arm, prestream_s=1.0, resume_s=resume_s, hover_norm=HOVER)
    if heartbeat:
        m.on_heartbeat(False, False)
    return m


def kinds(actions: list) -> list[type]:
    return [type(a) for a in actions]


def exit_code(actions: list) -> int | None:
    codes = [a.code for a in actions if isinstance(a, fl.Exit)]
    return codes[0] if codes else None


def to_offboard_request(m: fl.FlightMachine, t0: float = 0.0) -> float:
    """Prestream past its length with the stream check passed; returns the time of the request."""
    m.on_sample(t0, GROUND)
    assert kinds(m.on_sample(t0 + 1.0, GROUND)) == [fl.CheckStreams]
    # the verdict comes in the same sample, and OFFBOARD is asked for at once
    assert kinds(m.on_streams_checked(True)) == [fl.RequestOffboard, fl.Setpoint]
    return t0 + 1.0


def to_mission(m: fl.FlightMachine) -> float:
    """Through prestream, OFFBOARD, arming and lift-off; returns the time the mission started."""
    t = to_offboard_request(m)
    m.on_heartbeat(True, False)
    m.on_sample(t + 0.004, GROUND)  # OFFBOARD confirmed: Arm
    m.on_heartbeat(True, True)
    m.on_sample(t + 0.008, GROUND)  # armed: lift-off
    acts = m.on_sample(t + 0.5, (0.0, 0.0, 0.2))
    assert m.phase == fl.MISSION and fl.ResetControl in kinds(acts)
    return t + 0.5


def test_first_sample_starts_the_prestream_with_zero_thrust_on_the_ground() -> None:
    m = machine()
    acts = m.on_sample(0.0, (1.0, 2.0, 0.0))
    assert m.phase == fl.PRESTREAM and m.hold_point == (1.0, 2.0, 0.0)
    assert acts[-1] == fl.Setpoint(None, 0.0)


def test_nothing_is_streamed_before_the_autopilot_has_said_whether_it_is_armed_and_in_the_air() -> None:
    """A companion restarted while its vehicle flies in OFFBOARD's fallback: its first samples come
    before a HEARTBEAT (1 Hz). Zero thrust then would drop the vehicle, which returns to OFFBOARD as soon
    as setpoints flow; the machine streams nothing until the HEARTBEAT and, armed, EXTENDED_SYS_STATE,
    then a hold where the vehicle is."""
    m = machine(heartbeat=False)
    acts = m.on_sample(0.0, (0.0, 0.0, 2.0))
    assert kinds(acts) == [fl.Log, fl.Log] and "waiting for the autopilot" in acts[1].text
    assert m.on_sample(0.004, (0.0, 0.0, 2.0)) == []
    m.on_heartbeat(False, True)  # armed, in AUTO.LAND: landed state not yet known
    assert m.on_sample(0.5, (0.0, 0.0, 1.9)) == []
    m.on_landed_state(2)  # MAV_LANDED_STATE_IN_AIR
    hold = m.on_sample(0.6, (0.0, 0.0, 1.8))
    assert kinds(hold) == [fl.Setpoint] and hold[0].ref is not None and hold[0].ref.position_m == (0.0, 0.0, 2.0)
    # and the prestream's length counts from there
    assert kinds(m.on_sample(1.596, (0.0, 0.0, 1.8))) == [fl.Setpoint]
    assert kinds(m.on_sample(1.6, (0.0, 0.0, 1.8))) == [fl.CheckStreams]


def test_armed_without_extended_sys_state_the_rule_decides_after_a_second() -> None:
    m = machine(heartbeat=False)
    m.on_sample(0.0, GROUND)
    m.on_heartbeat(False, True)
    assert m.on_sample(0.996, GROUND) == []
    assert m.on_sample(1.0, GROUND) == [fl.Setpoint(None, 0.0)]  # armed, no landed state, not resumed: ground


def test_prestream_asks_for_the_stream_check_only_after_its_length() -> None:
    m = machine()
    m.on_sample(0.0, GROUND)
    assert kinds(m.on_sample(0.996, GROUND)) == [fl.Setpoint]
    assert kinds(m.on_sample(1.0, GROUND)) == [fl.CheckStreams]
    assert m.on_streams_checked(None) == [fl.Setpoint(None, 0.0)]  # not measurable yet: setpoint only
    assert kinds(m.on_sample(1.004, GROUND)) == [fl.CheckStreams]  # asked again until there is a verdict


def test_failed_stream_check_exits_1() -> None:
    m = machine()
    m.on_sample(0.0, GROUND)
    m.on_sample(1.0, GROUND)
    assert exit_code(m.on_streams_checked(False)) == 1


def test_offboard_is_requested_again_every_half_second_until_shown() -> None:
    m = machine()
    t = to_offboard_request(m)
    assert kinds(m.on_sample(t + 0.496, GROUND)) == [fl.Setpoint]
    assert kinds(m.on_sample(t + 0.504, GROUND)) == [fl.RequestOffboard, fl.Setpoint]


def test_offboard_shown_in_prestream_resets_the_controller() -> None:
    m = machine()
    to_offboard_request(m)
    assert kinds(m.on_heartbeat(True, False)) == [fl.ResetControl]
    assert m.on_heartbeat(True, False) == []  # only on the change


def test_disarmed_without_arm_flag_exits_2_at_offboard() -> None:
    m = machine(arm=False)
    t = to_offboard_request(m)
    m.on_heartbeat(True, False)
    assert exit_code(m.on_sample(t + 0.004, GROUND)) == 2


def test_arm_is_requested_then_repeated_each_second_until_the_heartbeat_shows_it() -> None:
    m = machine()
    t = to_offboard_request(m)
    m.on_heartbeat(True, False)
    acts = m.on_sample(t + 0.004, GROUND)
    assert fl.Arm in kinds(acts) and m.phase == fl.ARMING and acts[-1] == fl.Setpoint(None, 0.0)
    assert kinds(m.on_sample(t + 0.9, GROUND)) == [fl.Setpoint]
    assert kinds(m.on_sample(t + 1.1, GROUND)) == [fl.Arm, fl.Setpoint]
    m.on_heartbeat(True, True)
    m.on_sample(t + 1.2, GROUND)
    assert m.phase == fl.LIFTOFF


def test_armed_on_the_ground_at_offboard_goes_to_arming_without_a_request() -> None:
    m = machine(arm=False)
    t = to_offboard_request(m)
    m.on_heartbeat(True, True)
    acts = m.on_sample(t + 0.004, GROUND)
    assert fl.Arm not in kinds(acts) and m.phase == fl.ARMING


def test_liftoff_ramps_thrust_and_starts_the_mission_at_ten_centimetres() -> None:
    m = machine()
    t = to_offboard_request(m)
    m.on_heartbeat(True, True)
    m.on_sample(t + 0.004, GROUND)
    m.on_sample(t + 0.008, GROUND)  # lift-off from here
    assert m.phase == fl.LIFTOFF
    acts = m.on_sample(t + 0.258, (0.0, 0.0, 0.05))
    assert acts[-1].thrust_norm == pytest.approx(HOVER * (0.6 + 0.6 * 0.25))
    assert m.on_sample(t + 2.0, (0.0, 0.0, 0.05))[-1].thrust_norm == pytest.approx(HOVER * 1.15)  # capped
    acts = m.on_sample(t + 2.1, (0.0, 0.0, 0.11))
    assert kinds(acts)[:2] == [fl.ResetControl, fl.ResetEstimator] and m.phase == fl.MISSION
    assert isinstance(m.plan, MissionPlan) and m.plan.p0 == (0.0, 0.0, 0.11)


def test_no_liftoff_within_five_seconds_exits_1() -> None:
    m = machine()
    t = to_offboard_request(m)
    m.on_heartbeat(True, True)
    m.on_sample(t + 0.004, GROUND)
    m.on_sample(t + 0.008, GROUND)
    assert exit_code(m.on_sample(t + 4.9, GROUND)) is None
    assert exit_code(m.on_sample(t + 5.1, GROUND)) == 1


def test_mission_tracks_the_plan_and_counts_only_the_helix() -> None:
    m = machine()
    t = to_mission(m)
    plan = m.plan
    assert plan is not None
    sp = m.on_sample(t + 0.1, (0.0, 0.0, 0.3))[-1]
    assert sp.ref == plan.reference(t + 0.1) and not sp.tracking
    sp = m.on_sample(plan.t_helix + 1.0, (0.0, 0.0, 1.5))[-1]
    assert sp.tracking and sp.ref == plan.reference(plan.t_helix + 1.0)


def test_mission_end_hands_back_then_repeats_until_shown_then_exits_0() -> None:
    m = machine()
    to_mission(m)
    plan = m.plan
    assert plan is not None
    acts = m.on_sample(plan.t_end, (0.0, 0.0, 1.5))
    assert fl.HandBack(HELIX.end) in acts and m.phase == fl.LANDING and isinstance(acts[-1], fl.Setpoint)
    assert fl.HandBack not in kinds(m.on_sample(plan.t_end + 0.9, (0.0, 0.0, 1.5)))
    assert fl.HandBack in kinds(m.on_sample(plan.t_end + 1.1, (0.0, 0.0, 1.5)))
    assert m.on_heartbeat(False, True) == []  # leaving OFFBOARD while landing is what we asked for
    assert exit_code(m.on_sample(plan.t_end + 1.2, (0.0, 0.0, 1.4))) == 0 and m.phase == fl.DONE


def test_disarmed_while_landing_is_done() -> None:
    m = machine()
    to_mission(m)
    assert m.plan is not None
    m.on_sample(m.plan.t_end, (0.0, 0.0, 1.5))
    m.on_heartbeat(True, False)
    assert exit_code(m.on_sample(m.plan.t_end + 0.1, (0.0, 0.0, 0.0))) == 0


def test_mode_change_by_someone_else_in_flight_hands_back_with_exit_4() -> None:
    m = machine()
    to_mission(m)
    acts = m.on_heartbeat(False, True, "PX4 main mode 4")
    assert kinds(acts) == [fl.Log, fl.ResetControl, fl.ResetEstimator, fl.Exit] and exit_code(acts) == 4
    assert m.phase == fl.HANDED_BACK and "PX4 main mode 4" in acts[0].text


def test_link_loss_without_resume_exits_3() -> None:
    m = machine(resume_s=0.0)
    to_mission(m)
    assert exit_code(m.on_link_lost(50.0, 0.1)) == 3


def test_link_loss_forgets_the_mode_and_restarts_the_estimator() -> None:
    m = machine()
    to_mission(m)
    acts = m.on_link_lost(50.0, 0.1)
    assert m.phase == fl.LOST and m.offboard is None and m.watchdog_stops == 1
    assert fl.ResetEstimator(restart=True) in acts and fl.ResetControl in kinds(acts)
    assert m.on_link_lost(50.1, 0.1) == []  # once per loss
    # the failsafe's mode change while lost is not a hand-back
    assert m.on_heartbeat(False, True) == []


def test_link_loss_longer_than_resume_exits_3() -> None:
    m = machine(resume_s=2.0)
    to_mission(m)
    m.on_link_lost(50.0, 0.1)
    assert m.on_tick(51.9) == []
    assert exit_code(m.on_tick(52.1)) == 3


def test_resume_holds_where_telemetry_came_back_then_lands() -> None:
    m = machine()
    to_mission(m)
    m.on_link_lost(50.0, 0.1)
    here = (0.5, 0.4, 1.6)
    acts = m.on_sample(30.0, here)
    assert m.phase == fl.PRESTREAM and m.hold_point == here
    assert acts[-1].ref is not None and acts[-1].ref.position_m == here  # armed, airborne: a hold, not zero thrust
    m.on_sample(31.0, here)
    m.on_heartbeat(True, True)  # PX4 went back to OFFBOARD by itself once setpoints flowed
    acts = m.on_sample(31.004, here)
    assert m.phase == fl.MISSION and isinstance(m.plan, fl.HoldPlan) and m.plan.point == here
    acts = m.on_sample(m.plan.t_end, here)
    assert fl.HandBack(HELIX.end) in acts


def test_vehicle_disarmed_during_the_loss_is_not_rearmed() -> None:
    m = machine()
    to_mission(m)
    m.on_link_lost(50.0, 0.1)
    m.on_heartbeat(False, False)
    assert exit_code(m.on_sample(30.0, GROUND)) == 3


def test_airborne_vehicle_at_takeover_flies_the_mission_from_where_it_is() -> None:
    m = machine(arm=False)
    m.on_landed_state(2)  # MAV_LANDED_STATE_IN_AIR
    m.on_heartbeat(False, True)
    here = (3.0, 1.0, 2.0)
    m.on_sample(0.0, here)
    m.on_heartbeat(True, True)  # already in OFFBOARD (its user mode)
    m.on_sample(1.0, here)
    m.on_streams_checked(True)
    assert m.phase == fl.MISSION and isinstance(m.plan, MissionPlan)
    assert m.plan.start == here and m.plan.t_hover1 == pytest.approx(1.0)


def test_stop_in_flight_lands_and_waits_at_most_five_seconds() -> None:
    m = machine()
    to_mission(m)
    acts = m.on_stop("SIGTERM", 100.0)
    assert fl.HandBack("land") in acts and m.phase == fl.LANDING and m.end_mode() == "land"
    assert m.on_stop("SIGTERM", 100.5) == []
    assert m.on_tick(104.9) == []
    assert exit_code(m.on_tick(105.1)) == 1


def test_stop_while_arming_holds_the_prestream_point_while_landing() -> None:
    m = machine()
    t = to_offboard_request(m)
    m.on_heartbeat(True, True)
    m.on_sample(t + 0.004, GROUND)
    assert m.phase == fl.ARMING
    m.on_stop("SIGINT", 10.0)
    assert isinstance(m.plan, fl.HoldPlan) and m.plan.point == GROUND and m.phase == fl.LANDING


def test_stop_with_nothing_in_flight_exits_0_at_once() -> None:
    m = machine()
    m.on_sample(0.0, GROUND)
    assert exit_code(m.on_stop("SIGTERM", 1.0)) == 0


def test_stop_while_landing_waits_for_the_landing() -> None:
    m = machine()
    to_mission(m)
    assert m.plan is not None
    m.on_sample(m.plan.t_end, (0.0, 0.0, 1.5))
    acts = m.on_stop("SIGTERM", 10.0)
    assert kinds(acts) == [fl.Log] and m.phase == fl.LANDING


def test_fixed_time_helix_restarts_controller_and_estimator_once_at_its_start() -> None:
    mission = dataclasses.replace(HELIX, helix_start_s=20.0)
    m = machine(mission=mission)
    to_mission(m)
    assert m.plan is not None and m.plan.t_helix == 20.0
    acts = m.on_sample(20.0, (0.0, 0.0, 1.5))
    assert fl.ResetControl in kinds(acts) and fl.ResetEstimator in kinds(acts)
    assert fl.ResetControl not in kinds(m.on_sample(20.004, (0.0, 0.0, 1.5)))


def test_link_loss_before_any_telemetry_or_after_done_is_ignored() -> None:
    m = machine()
    assert m.on_link_lost(1.0, 0.1) == [] and m.phase == fl.WAIT_TELEMETRY
    to_mission(m)
    assert m.plan is not None
    m.on_sample(m.plan.t_end, (0.0, 0.0, 1.5))
    m.on_heartbeat(False, True)
    m.on_sample(m.plan.t_end + 0.1, (0.0, 0.0, 1.5))
    assert m.phase == fl.DONE and m.on_link_lost(200.0, 0.1) == []
