"""The output driver's view of the motor commands, as PX4's ``actuator_outputs`` carries it (what the
SITL's ACTUATOR_OUTPUT_STATUS and ESC_STATUS report). Pure: parameters and
commands in, numbers out.

PX4's mixer module (``src/lib/mixer_module/mixer_module.cpp``, ``output_limit_calc_single`` and the
OFF state of ``output_limit_calc``): a motor command u in [0, 1] becomes
``round(MIN + (MAX - MIN) * u)`` on the output whose ``PWM_MAIN_FUNCn`` is that motor (reversed
outputs, ``PWM_MAIN_REV``, take 1 - u); disarmed, or a disabled function, gives ``PWM_MAIN_DISn``.
The PX4 SITL publishes these microseconds (``pwm_out_sim`` keeps its 0..1 copy on a separate topic),
so ACTUATOR_OUTPUT_STATUS from a PX4 SITL is in microseconds too. ``active`` is PX4's output count
(``act.noutputs``), not a bitmask. The 500 ms arming ramp of some drivers is not modelled.

ESC telemetry: with the vehicle's ``max_rpm``, each rotor's speed is that of a healthy rotor at its
lagged command (a loss of effectiveness is a thrust loss at the same speed: a damaged propeller).
"""

from __future__ import annotations

from collections.abc import Sequence

from companion.link.motor_outputs import MOTOR1_FUNCTION, rpm_from_signal
from companion.vehicle import RotorSet

N_OUTPUTS = 8


def output_values(signals: Sequence[float], armed: bool, params: object) -> list[float]:
    """The ``N_OUTPUTS`` raw output values for the motor commands ``signals`` (motor 1 first).
    ``params`` is a ParamStore (``get(name)``); with ``SIM_ACT_NORM`` = 1 the commands go out as 0..1
    in the first four entries (the project's old behaviour)."""
    get = params.get  # type: ignore[attr-defined]
    if get("SIM_ACT_NORM"):
        return [float(x) if armed else 0.0 for x in signals] + [0.0] * (N_OUTPUTS - len(signals))
    rev = int(get("PWM_MAIN_REV"))
    out = []
    for n in range(1, N_OUTPUTS + 1):
        motor = int(get(f"PWM_MAIN_FUNC{n}")) - MOTOR1_FUNCTION
        if not armed or not 0 <= motor < len(signals):
            out.append(float(get(f"PWM_MAIN_DIS{n}")))
            continue
        u = min(1.0, max(0.0, float(signals[motor])))
        if rev >> (n - 1) & 1:
            u = 1.0 - u
        lo, hi = get(f"PWM_MAIN_MIN{n}"), get(f"PWM_MAIN_MAX{n}")
        if lo > hi:
            lo, hi = hi, lo
        out.append(float(round(lo + (hi - lo) * u)))
    return out


def esc_rpm(lagged_signals: Sequence[float], rotors: RotorSet, armed: bool) -> list[int]:
    """Measured rotor speeds [rpm] for ESC_STATUS (needs ``rotors.max_rpm``)."""
    if rotors.max_rpm is None:
        raise ValueError("ESC telemetry needs max_rpm in the vehicle file's [rotors] table")
    if not armed:
        return [0] * len(lagged_signals)
    return [round(rpm_from_signal(u, rotors, rotors.max_rpm)) for u in lagged_signals]
