"""ArduPilot's pose, LOCAL_POSITION_NED + ATTITUDE_QUATERNION paired by time (companion/link/pose.py)."""

from __future__ import annotations

import math

import pytest

from companion.link import frames
from companion.link.pose import PoseAssembler
from companion.rotation import euler_to_quat


def test_samples_with_the_same_stamp_pair_once_in_internal_frames() -> None:
    a = PoseAssembler()
    q_internal = euler_to_quat(0.1, -0.2, 0.3)
    q_ned = frames.quat_internal_to_ned(q_internal)
    assert a.on_local_position(1000, (1.0, 2.0, -3.0), (0.5, -0.5, -1.0)) is None  # waits for the attitude
    st = a.on_attitude_quaternion(1000, q_ned, (0.01, 0.02, 0.03))
    assert st is not None and st.t_s == pytest.approx(1.0)
    assert st.position_m == pytest.approx(frames.ned_to_internal((1.0, 2.0, -3.0)))
    assert st.velocity_m_s == pytest.approx(frames.ned_to_internal((0.5, -0.5, -1.0)))
    assert st.attitude_q == pytest.approx(q_internal, abs=1e-12)
    assert st.body_rates_rad_s == pytest.approx(frames.frd_to_flu((0.01, 0.02, 0.03)))
    assert a.on_attitude_quaternion(1000, q_ned, (0.0, 0.0, 0.0)) is None  # the position was used


def test_an_older_position_is_carried_to_the_attitude_time_by_its_velocity() -> None:
    a = PoseAssembler(window_ms=8)
    a.on_local_position(2000, (0.0, 0.0, -1.0), (2.0, 0.0, -1.0))
    st = a.on_attitude_quaternion(2004, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert st is not None and st.t_s == pytest.approx(2.004)
    assert st.position_m == pytest.approx(frames.ned_to_internal((0.008, 0.0, -1.004)))


def test_samples_further_apart_than_the_window_do_not_pair_and_are_counted() -> None:
    a = PoseAssembler(window_ms=8)
    a.on_local_position(0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert a.on_attitude_quaternion(20, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0)) is None
    assert a.on_local_position(24, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)) is not None  # pairs with the attitude at 20
    assert a.unpaired == 1  # the position at 0 never found its attitude


def test_non_finite_or_degenerate_samples_are_dropped() -> None:
    a = PoseAssembler()
    assert a.on_local_position(0, (math.nan, 0.0, 0.0), (0.0, 0.0, 0.0)) is None
    assert a.on_attitude_quaternion(0, (0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0)) is None
    assert a.on_attitude_quaternion(0, (1.0, 0.0, 0.0, 0.0), (math.inf, 0.0, 0.0)) is None
    assert a.invalid == 3
