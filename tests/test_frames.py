"""companion/link/frames.py: round trips and known rotations (property-tested)."""

from __future__ import annotations

import math

from hypothesis import given
from hypothesis import strategies as st

from companion.link import frames
from companion.rotation import euler_to_quat, quat_to_euler, quat_to_matrix

angle = st.floats(min_value=-3.1, max_value=3.1)
pitch = st.floats(min_value=-1.5, max_value=1.5)
num = st.floats(min_value=-1e3, max_value=1e3)


@given(num, num, num)
def test_vector_round_trip(x: float, y: float, z: float) -> None:
    assert frames.internal_to_ned(frames.ned_to_internal((x, y, z))) == (x, y, z)


def test_known_vectors() -> None:
    # 1 m up is -1 m "down"; a point east is at negative internal y (y points west)
    assert frames.ned_to_internal((0.0, 0.0, -1.0)) == (0.0, 0.0, 1.0)
    assert frames.ned_to_internal((0.0, 2.0, 0.0)) == (0.0, -2.0, 0.0)
    # gravity in NED (0, 0, +g) is (0, 0, -g) inside
    assert frames.ned_to_internal((0.0, 0.0, 9.81))[2] == -9.81


@given(angle, pitch, angle)
def test_quaternion_and_euler_agree(roll: float, p: float, yaw: float) -> None:
    q_ned = euler_to_quat(roll, p, yaw)  # the ZYX formulas are frame-agnostic
    q_int = frames.quat_ned_to_internal(q_ned)
    e_int = frames.euler_ned_to_internal(roll, p, yaw)
    got = quat_to_euler(q_int)
    for a, b in zip(got, e_int, strict=True):
        assert abs(math.remainder(a - b, 2 * math.pi)) < 1e-9


@given(angle, pitch, angle, num, num, num)
def test_rotating_a_vector_commutes_with_the_conversion(roll, p, yaw, x, y, z) -> None:
    # R_int * T(v) == T(R_ned * v): the conversion is consistent for vectors and attitudes
    q_ned = euler_to_quat(roll, p, yaw)
    R_ned = quat_to_matrix(q_ned)
    R_int = quat_to_matrix(frames.quat_ned_to_internal(q_ned))
    v = (x, y, z)
    lhs = [sum(R_int[i][k] * frames.frd_to_flu(v)[k] for k in range(3)) for i in range(3)]
    rv = [sum(R_ned[i][k] * v[k] for k in range(3)) for i in range(3)]
    rhs = frames.ned_to_internal(rv)
    assert max(abs(a - b) for a, b in zip(lhs, rhs, strict=True)) < 1e-9


def test_nose_up_pitch_in_ned_is_nose_up_inside() -> None:
    # +pitch in NED/FRD raises the nose; inside (FLU, z up) nose-up is -pitch about +y (left)
    q = frames.quat_ned_to_internal(euler_to_quat(0.0, 0.3, 0.0))
    R = quat_to_matrix(q)
    nose = (R[0][0], R[1][0], R[2][0])
    assert nose[2] > 0.29
