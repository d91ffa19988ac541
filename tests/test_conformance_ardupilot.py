"""The ArduCopter-like core against ArduPilot's own tests (docs/design/conformance.md): each test
names the upstream file it takes its numbers from.

- ``libraries/AP_Math/tests/test_sqrt_controller.cpp``: sqrt_controller and inv_sqrt_controller;
- ``libraries/AP_Motors/examples/expo_inverse_test``: the thrust curve's round trip (the example
  prints the largest error; here it is asserted).
"""

from __future__ import annotations

import pytest

from sitl.autopilot.ardupilot_control import (
    actuator_to_thrust,
    inv_sqrt_controller,
    sqrt_controller,
    thrust_to_actuator,
)


@pytest.mark.parametrize(("error", "p", "limit", "dt", "expected"), [
    (5.0, 0.1, 1.0, 0.2, 0.5),
    (-5.0, 0.1, 1.0, 0.2, -0.5),
    (5.0, 0.2, 1.0, 0.2, 1.0),
    (0.0, 0.1, 1.0, 0.2, 0.0),
    (0.0, 0.0, 0.0, 0.0, 0.0),
])
def test_sqrt_controller_matches_ardupilots_test_cases(error: float, p: float, limit: float, dt: float,
                                                        expected: float) -> None:
    """test_sqrt_controller.cpp: sqrt_controller(error, p, second_order_limit, dt)."""
    assert sqrt_controller(error, p, limit, dt) == pytest.approx(expected, abs=1e-6)


@pytest.mark.parametrize(("error", "p", "limit"), [(5.0, 0.1, 1.0), (-5.0, 0.1, 1.0), (5.0, 0.2, 1.0),
                                                   (80.0, 0.5, 2.0), (-300.0, 0.5, 2.0), (40.0, 0.0, 3.0),
                                                   (0.7, 3.0, 0.0)])
def test_inv_sqrt_controller_gives_the_error_back(error: float, p: float, limit: float) -> None:
    """test_sqrt_controller.cpp: inv_sqrt_controller(sqrt_controller(e, p, limit, 0), p, limit) = e,
    in the linear region and beyond it (the square-root branch), for p = 0 and for no limit."""
    out = sqrt_controller(error, p, limit, 0.0)
    assert inv_sqrt_controller(out, p, limit) == pytest.approx(error, rel=1e-9, abs=1e-9)


def test_sqrt_controller_is_linear_near_zero_and_a_square_root_beyond_limit_over_p_squared() -> None:
    p, limit = 0.5, 2.0  # linear up to 8
    assert sqrt_controller(8.0, p, limit, 0.0) == pytest.approx(4.0)
    assert sqrt_controller(80.0, p, limit, 0.0) == pytest.approx((2 * 2.0 * (80.0 - 4.0)) ** 0.5)
    assert sqrt_controller(1.0, p, limit, 0.1) == pytest.approx(0.5)  # |e| / dt = 10 does not bind
    assert sqrt_controller(1.0, 50.0, 0.0, 0.01) == pytest.approx(50.0)  # 1 / 0.01 = 100 does not bind
    assert sqrt_controller(1.0, 500.0, 0.0, 0.01) == pytest.approx(100.0)  # it binds


def test_thrust_curve_round_trip_over_every_expo_and_thrust() -> None:
    """expo_inverse_test: MOT_THST_EXPO -1..1 and thrust 0..1 in steps of 0.01 (MOT_SPIN_MIN 0.15,
    MOT_SPIN_MAX 0.95, ArduCopter's defaults): actuator_to_thrust(thrust_to_actuator(t)) = t; the
    largest error measured is 8e-15, asserted at 1e-9."""
    worst = 0.0
    for ie in range(-100, 101):
        e = ie / 100.0
        for it in range(101):
            t = it / 100.0
            a = thrust_to_actuator(t, e, 0.15, 0.95)
            assert 0.15 - 1e-12 <= a <= 0.95 + 1e-12
            worst = max(worst, abs(actuator_to_thrust(a, e, 0.15, 0.95) - t))
    assert worst < 1e-9
