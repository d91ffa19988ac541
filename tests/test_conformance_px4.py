"""The PX4-like core against PX4's own unit tests (docs/design/conformance.md): each test names the
upstream test file and case it takes its numbers from, and feeds our law the upstream inputs.

- ``src/lib/control_allocation/control_allocation/ControlAllocationSequentialDesaturationTest.cpp``
  (older trees: ``src/modules/control_allocator/ControlAllocation/``): the seven airmode-disabled cases;
- ``src/lib/rate_control/rate_control_test.cpp``: AllZeroCase; the anti-windup has no upstream vector
  and is checked against the formula of ``rate_control.cpp``;
- ``src/modules/mc_att_control/AttitudeControl/AttitudeControlTest.cpp``: AllZeroCase,
  YawWeightScaling and AttitudeControlConvergence (the 64 ordered pairs).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from sitl.autopilot.control import I_REDUCTION_RATE, attitude_rates, mix_allocate, qcanonical, qmul, rate_control

# ControlAllocationSequentialDesaturationTest: rotors at (x, y) = (1, 1), (-1, -1), (1, -1), (-1, 1),
# axis (0, 0, -1), CT 1, KM +0.05, +0.05, -0.05, -0.05; the mix is not normalised. Its pseudo-inverse
# columns per motor (roll, pitch, yaw, thrust z in FRD):
ROLL = [-0.25, 0.25, 0.25, -0.25]
PITCH = [0.25, -0.25, 0.25, -0.25]
YAW = [5.0, 5.0, -5.0, -5.0]
THRUST_Z = [-0.25] * 4


def _allocate(roll: float = 0.0, pitch: float = 0.0, yaw: float = 0.0, thrust_z: float = 0.0) -> list[float]:
    """Our mix_allocate on the test's geometry: its thrust column is ours negated (FRD z down) and its
    collective -thrust_z; the other columns are passed as they are (the law is linear per column)."""
    c_t = [-x for x in THRUST_Z]
    mix = np.array([ROLL, PITCH, YAW, c_t]).T  # motors x (roll, pitch, yaw, thrust)
    bn = np.linalg.pinv(mix).tolist()
    out = [0.0] * 4
    mix_allocate(roll, pitch, yaw, -thrust_z, ROLL, PITCH, YAW, c_t, [-x for x in c_t], [1.0] * 4, [1.15] * 4,
                 bn, out, [False] * 3, [False] * 3)
    return out


@pytest.mark.parametrize(("case", "setpoint", "expected"), [
    ("AirmodeDisabledOnlyYaw", {"yaw": 1.0}, [0.0, 0.0, 0.0, 0.0]),
    ("AirmodeDisabledThrustZ", {"thrust_z": -0.75}, [0.1875] * 4),
    ("AirmodeDisabledThrustAndYaw", {"thrust_z": -0.75, "yaw": 0.02}, [0.2875, 0.2875, 0.0875, 0.0875]),
    ("AirmodeDisabledThrustAndSaturatedYaw", {"thrust_z": -0.75, "yaw": 0.25}, [0.375, 0.375, 0.0, 0.0]),
    ("AirmodeDisabledThrustAndPitch", {"thrust_z": -0.75, "pitch": 0.1}, [0.2125, 0.1625, 0.2125, 0.1625]),
    ("AirmodeDisabledReducedThrustAndYaw", {"thrust_z": -3.2, "yaw": 1.0}, [1.0, 1.0, 0.3, 0.3]),
    ("AirmodeDisabledReducedThrustAndPitch", {"thrust_z": -3.0, "pitch": 2.0}, [1.0, 0.0, 1.0, 0.0]),
])
def test_sequential_desaturation_matches_px4s_airmode_disabled_cases(case: str, setpoint: dict[str, float],
                                                                     expected: list[float]) -> None:
    """ControlAllocationSequentialDesaturationTest, tolerance 1e-4 as upstream."""
    assert _allocate(**setpoint) == pytest.approx(expected, abs=1e-4), case


def _rates(rate: list[float], sp: list[float], accel: list[float], dt: float, integral: list[float],
           sat_pos: tuple[bool, ...] = (False,) * 3, sat_neg: tuple[bool, ...] = (False,) * 3,
           landed: bool = False) -> tuple[float, float, float]:
    # PX4's defaults (mc_rate_control_params.c): P 0.15/0.15/0.2, I 0.2/0.2/0.1, D 0.003/0.003/0, K 1,
    # integrator limit 0.3
    return rate_control(rate, sp, accel, dt, landed, [0.15, 0.15, 0.2], [0.2, 0.2, 0.1], [0.003, 0.003, 0.0],
                        [0.0] * 3, [1.0] * 3, [0.3] * 3, integral, list(sat_pos), list(sat_neg))


def test_rate_control_all_zero_case_gives_zero_torque() -> None:
    """rate_control_test.cpp AllZeroCase: zero rate, setpoint and acceleration, dt 0."""
    integral = [0.0, 0.0, 0.0]
    assert _rates([0.0] * 3, [0.0] * 3, [0.0] * 3, 0.0, integral) == (0.0, 0.0, 0.0)
    assert integral == [0.0, 0.0, 0.0]


def test_rate_control_anti_windup_follows_rate_control_cpp() -> None:
    """rate_control.cpp updateIntegral (no upstream vector): the integrator grows by
    f K I e dt with f = max(0, 1 - (e / 400 deg/s)^2), is used before its update, unwinds only on a
    saturated side, is clamped to the limit and frozen while landed."""
    e, dt = 0.5, 0.004
    integral = [0.0, 0.0, 0.0]
    tau = _rates([0.0] * 3, [e, e, e], [0.0] * 3, dt, integral)
    assert tau == pytest.approx((0.15 * e, 0.15 * e, 0.2 * e))  # the integrator before its update: 0
    f = 1.0 - (e / I_REDUCTION_RATE) ** 2
    assert integral == pytest.approx([f * 0.2 * e * dt, f * 0.2 * e * dt, f * 0.1 * e * dt])
    # saturated positive on roll: a positive error may not grow it, a negative one unwinds it
    before = list(integral)
    _rates([0.0] * 3, [e, e, e], [0.0] * 3, dt, integral, sat_pos=(True, False, False))
    assert integral[0] == before[0] and integral[1] > before[1]
    _rates([0.0] * 3, [-e, 0.0, 0.0], [0.0] * 3, dt, integral, sat_pos=(True, False, False))
    assert integral[0] < before[0]
    # an error of 400 deg/s or more adds nothing; the limit holds; landed freezes it
    still = list(integral)
    _rates([0.0] * 3, [I_REDUCTION_RATE, 0.0, 0.0], [0.0] * 3, dt, integral)
    assert integral[0] == pytest.approx(still[0], abs=1e-15)
    big = [0.0, 0.0, 0.0]
    for _ in range(20000):
        _rates([0.0] * 3, [1.0, 1.0, 1.0], [0.0] * 3, dt, big)
    assert big == pytest.approx([0.3, 0.3, 0.3])
    frozen = list(still)
    _rates([0.0] * 3, [e, e, e], [0.0] * 3, dt, frozen, landed=True)
    assert frozen == still


def test_attitude_control_all_zero_case_gives_zero_rates() -> None:
    """AttitudeControlTest.cpp AllZeroCase: identity attitude, default (identity) setpoint."""
    assert attitude_rates((1.0, 0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (6.5, 6.5, 2.8), 0.4,
                          (1000.0,) * 3) == (0.0, 0.0, 0.0)


def test_attitude_control_yaw_weight_scaling() -> None:
    """AttitudeControlTest.cpp YawWeightScaling: gains (6.5, 6.5, 2.8), yaw weight 0.4, a pure 0.1 rad
    yaw setpoint from identity: (0, 0, 0.28) within 1e-4; with yaw weight 0: zero, no NaN."""
    q_sp = (math.cos(0.05), 0.0, 0.0, math.sin(0.05))
    rates = attitude_rates((1.0, 0.0, 0.0, 0.0), q_sp, (6.5, 6.5, 2.8), 0.4, (1000.0,) * 3)
    assert rates == pytest.approx((0.0, 0.0, 0.28), abs=1e-4)
    zero = attitude_rates((1.0, 0.0, 0.0, 0.0), q_sp, (6.5, 6.5, 2.8), 0.0, (1000.0,) * 3)
    assert all(math.isfinite(x) for x in zero) and zero == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)


CONVERGENCE_QUATERNIONS = [(1.0, 0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0),
                           (0.698, 0.024, -0.681, -0.220), (-0.820, -0.313, 0.225, -0.423),
                           (0.599, -0.172, 0.755, -0.204), (0.216, -0.662, 0.290, -0.656)]


def _normalised(q: tuple[float, ...]) -> tuple[float, float, float, float]:
    n = math.sqrt(sum(x * x for x in q))
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def _axis_angle(v: tuple[float, float, float]) -> tuple[float, float, float, float]:
    a = math.sqrt(sum(x * x for x in v))
    if a < 1e-12:
        return (1.0, 0.0, 0.0, 0.0)
    s = math.sin(a / 2.0) / a
    return (math.cos(a / 2.0), v[0] * s, v[1] * s, v[2] * s)


@pytest.mark.parametrize(("start", "goal"), list(itertools.product(range(8), range(8))))
def test_attitude_control_converges_for_every_pair_of_the_upstream_quaternions(start: int, goal: int) -> None:
    """AttitudeControlTest.cpp AttitudeControlConvergence: gains (0.5, 0.6, 0.3), yaw weight 0.4, rate
    limit 100; q <- -(q x AxisAngle(rate_sp)) (the sign flip tests against unwinding) while the rate
    setpoint's norm decreases; then canonical(q) = canonical(goal) (1e-4), in fewer than 100 steps."""
    q = _normalised(CONVERGENCE_QUATERNIONS[start])
    q_goal = _normalised(CONVERGENCE_QUATERNIONS[goal])
    norm = math.inf
    steps = 0
    while steps < 100:
        steps += 1
        sp = attitude_rates(q, q_goal, (0.5, 0.6, 0.3), 0.4, (100.0,) * 3)
        q = qmul(q, _axis_angle(sp))
        q = (-q[0], -q[1], -q[2], -q[3])
        n = math.sqrt(sum(x * x for x in sp))
        if n >= norm:
            break
        norm = n
    assert steps < 100
    assert qcanonical(q) == pytest.approx(qcanonical(q_goal), abs=1e-4)


# -- the gyro path, loop rate and v1.16's yaw torque filter (no upstream vectors: from the formulas) --------


def test_gyro_lowpass_is_a_unit_gain_butterworth_3_db_down_at_imu_gyro_cutoff() -> None:
    """LowPassFilter2p's biquad at 1 kHz, 40 Hz: |H(1)| = 1 and |H(e^{j 2 pi 40/1000})| = 1/sqrt(2) (the
    pre-warped bilinear transform puts the cutoff exactly); a cutoff at or above Nyquist passes the input."""
    from sitl.autopilot.control import butterworth_lowpass

    b0, b1, b2, a1, a2 = butterworth_lowpass(1000.0, 40.0)
    assert (b0 + b1 + b2) / (1.0 + a1 + a2) == pytest.approx(1.0, abs=1e-12)
    z = np.exp(-1j * 2.0 * math.pi * 40.0 / 1000.0)
    h = (b0 + b1 * z + b2 * z * z) / (1.0 + a1 * z + a2 * z * z)
    assert abs(h) == pytest.approx(1.0 / math.sqrt(2.0), abs=1e-9)
    assert butterworth_lowpass(1000.0, 500.0) == (1.0, 0.0, 0.0, 0.0, 0.0)
    assert butterworth_lowpass(1000.0, 0.0) == (1.0, 0.0, 0.0, 0.0, 0.0)


def test_gyro_path_filters_the_rate_and_differentiates_the_filtered_rate() -> None:
    """gyro_filter_step: a constant rate passes unchanged from the first sample (the filters reset to it);
    a ramp of 2 rad/s/s gives, once settled, the angular acceleration 2 through the D-term AlphaFilter,
    and a rate lagging the ramp by the Butterworth's group delay at DC (sqrt(2) / (2 pi 40 Hz) = 5.6 ms)."""
    from sitl.autopilot.control import GYRO_STATE, gyro_filter_step, gyro_path_params
    from sitl.autopilot.params import ParamStore

    GP = gyro_path_params(ParamStore(), 1e-3)
    assert GP[5] == pytest.approx(1e-3 / (1.0 / (2.0 * math.pi * 20.0) + 1e-3))  # IMU_DGYRO_CUTOFF 20 Hz
    G = np.zeros(GYRO_STATE)
    for _ in range(10):
        gyro_filter_step(G, GP, (0.3, -0.2, 0.1), 1e-3)
        assert G[6:9] == pytest.approx([0.3, -0.2, 0.1], abs=1e-12) and G[12:15] == pytest.approx([0.0] * 3, abs=1e-9)
    G = np.zeros(GYRO_STATE)
    for k in range(2000):
        gyro_filter_step(G, GP, (2.0 * k * 1e-3, 0.0, 0.0), 1e-3)
    assert G[12] == pytest.approx(2.0, rel=1e-6)
    delay_s = (2.0 * 1999e-3 - G[6]) / 2.0
    assert delay_s == pytest.approx(math.sqrt(2.0) / (2.0 * math.pi * 40.0), rel=0.02)


def test_the_rate_loop_runs_on_every_third_1_khz_gyro_sample_and_holds_the_outputs_between() -> None:
    """VehicleAngularVelocity publishes every roundf(2500 us / 1000 us) = 3 samples at IMU_GYRO_RATEMAX
    400 Hz (5 at 2 kHz): the controllers and mixer run then, with dt = 3 ms, and the motor signals hold."""
    from companion.vehicle import load_vehicle
    from sitl.autopilot.control import rate_loop_period_steps
    from sitl.autopilot.core import AutopilotCore, Setpoint
    from sitl.campaign.flight import px4_params
    from sitl.plant.jsbsim_engine import make_plant

    assert rate_loop_period_steps(400.0, 1e-3) == 3 and rate_loop_period_steps(400.0, 5e-4) == 5
    assert rate_loop_period_steps(1000.0, 1e-3) == 1
    veh = load_vehicle()
    core = AutopilotCore(veh, px4_params(veh), compiled=False)
    core.armed, core.nav_state = True, "OFFBOARD"
    s = make_plant("native", veh, ground_z_m=None).initial_state(position_m=(0.0, 0.0, 5.0))
    changed = []
    last = None
    for k in range(30):
        core.offboard_setpoint(Setpoint(k * 1e-3, "rates", 0.5, rates=(0.2 * k, 0.0, 0.0)))
        u = list(core.step(k * 1e-3, s, 1e-3))
        changed.append(u != last)
        last = u
    assert core.rate_loop_steps == 3
    assert [k for k, c in enumerate(changed) if c] == list(range(0, 30, 3))


@pytest.mark.parametrize("version, filtered", [("1.16", True), ("1.15", False)])
def test_v1_16_low_passes_the_yaw_torque_at_mc_yaw_tq_cutoff_and_v1_15_does_not(version: str, filtered: bool) -> None:
    """MulticopterRateControl (v1.16, PR #24173): torque_setpoint(2) through an AlphaFilter at
    MC_YAW_TQ_CUTOFF 2 Hz (time constant 79.6 ms), run at the loop's dt. A constant yaw torque demand:
    after one time constant the filtered torque is 1 - 1/e of it (63.2 %, within the discretisation);
    v1.15 has no such parameter and passes the torque."""
    from sitl.autopilot.control import GYRO_STATE, yaw_torque_lowpass
    from sitl.autopilot.params import ParamStore, px4_definitions

    store = ParamStore(px4_definitions(version))
    assert ("MC_YAW_TQ_CUTOFF" in store) is filtered
    from sitl.autopilot.control import gyro_path_params

    tc = gyro_path_params(store, 1e-3)[7]
    G = np.zeros(GYRO_STATE)
    dt = 3e-3
    out = [yaw_torque_lowpass(G, 0.1, dt, tc) for _ in range(round(1.0 / (2.0 * math.pi * 2.0) / dt))]
    if filtered:
        assert tc == pytest.approx(1.0 / (2.0 * math.pi * 2.0))
        assert out[-1] / 0.1 == pytest.approx(1.0 - math.exp(-1.0), abs=0.01)
    else:
        assert tc == 0.0 and out[0] == 0.1


def test_a_nan_rate_setpoint_axis_takes_the_rate_measured_when_it_arrives_and_holds_it() -> None:
    """MulticopterRateControl::Run copies the setpoint on arrival, a NaN axis replaced by the rate then;
    until the next setpoint that value is held (not the rate of each later step)."""
    from companion.vehicle import load_vehicle
    from sitl.autopilot.core import AutopilotCore, Setpoint
    from sitl.campaign.flight import px4_params
    from sitl.plant.jsbsim_engine import make_plant

    veh = load_vehicle()
    core = AutopilotCore(veh, px4_params(veh), compiled=False)
    core.armed, core.nav_state = True, "OFFBOARD"
    s = make_plant("native", veh, ground_z_m=None).initial_state(position_m=(0.0, 0.0, 5.0),
                                                                 body_rates_rad_s=(0.0, 0.0, 0.4))
    core.offboard_setpoint(Setpoint(0.0, "rates", 0.5, rates=(0.0, 0.0, math.nan)))
    core.step(0.0, s, 1e-3)
    assert core.rates_sp[2] == pytest.approx(0.4)
    s2 = s._replace(body_rates_rad_s=(0.0, 0.0, -0.3))
    for k in range(1, 7):
        core.step(k * 1e-3, s2, 1e-3)
    assert core.rates_sp[2] == pytest.approx(0.4)


def test_no_axis_is_saturated_while_the_unallocated_torque_is_under_px4s_threshold() -> None:
    """publish_control_allocator_status: torque_setpoint_achieved while |unallocated|^2 < 1e-6, and then
    no saturation flag, even for an axis beyond FLT_EPSILON; past it, each axis by its sign."""
    from companion.vehicle import load_vehicle
    from sitl.autopilot.control import Mixer

    m = Mixer(load_vehicle())
    _, pos, neg = m.allocate((0.0, 0.0, 0.0), 0.5)
    assert not any(pos) and not any(neg)
    _, pos, neg = m.allocate((0.0, 0.0, 0.9), 0.5)  # yaw far beyond what the motors can give
    assert pos[2] and not neg[2]
