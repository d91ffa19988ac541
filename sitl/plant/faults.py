"""Actuator fault models and their schedules (pure: evaluated as functions of sim time).

Two families:

* **Rotor faults** (physical, what the SITL autopilot's motors suffer): per rotor, loss of
  effectiveness (factor 0..1 on the produced thrust), additive thrust bias [N], stuck at a thrust
  [N], motor off.
* **Virtual-input faults** (docs/design/control.md Eq. 8, the paper's model): ``u_f = rho * u + u_b`` on
  the generalized inputs U1..U4 (thrust [N], body torques [N*m]).

Each fault carries a :class:`Profile`: a step at ``start_s``, a linear ramp over ``ramp_s``, or an
intermittent on/off square wave, optionally ending at ``end_s``. Faults switch exactly at sample
boundaries: the plant evaluates them once per step at the step's start time (docs/design/control.md 5.2 item 9).
Several faults on one channel combine: effectiveness factors multiply, biases add.

A schedule can be changed at run time (``add``, ``clear``) by a shell (bridge, fault injection);
the autopilot core never sees it, as on a real vehicle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from companion.jit import law

INF = math.inf


class FaultError(ValueError):
    """An invalid fault: effectiveness outside [0, 1], unknown rotor, bad timing."""


@dataclass(frozen=True, slots=True)
class Profile:
    """When a fault acts. ``level(t)`` is the fraction of the fault applied, in [0, 1]."""

    kind: str = "step"  # "step", "ramp" or "intermittent"
    start_s: float = 0.0
    end_s: float = INF
    ramp_s: float = 0.0  # ramp duration (kind "ramp")
    period_s: float = 1.0  # on/off period (kind "intermittent")
    duty: float = 0.5  # fraction of each period the fault is on (kind "intermittent")

    def __post_init__(self) -> None:
        if self.kind not in ("step", "ramp", "intermittent"):
            raise FaultError(
                f"fault profile kind must be step, ramp or intermittent, got {self.kind!r}"
            )
        if not (math.isfinite(self.start_s) and self.start_s >= 0.0):
            raise FaultError(f"fault start must be a finite time >= 0 s, got {self.start_s}")
        if not self.end_s > self.start_s:
            raise FaultError(f"fault end ({self.end_s} s) must be after its start ({self.start_s} s)")
        if self.kind == "ramp" and not self.ramp_s > 0.0:
            raise FaultError(f"a ramp fault needs ramp_s > 0, got {self.ramp_s}")
        if self.kind == "intermittent" and not (self.period_s > 0.0 and 0.0 < self.duty <= 1.0):
            raise FaultError(
                "an intermittent fault needs period_s > 0 and 0 < duty <= 1, "
                f"got {self.period_s}, {self.duty}"
            )

    def level(self, t: float) -> float:
        return profile_level(PROFILE_KINDS[self.kind], self.start_s, self.end_s, self.ramp_s, self.period_s,
                             self.duty, t)

    def row(self) -> tuple[float, float, float, float, float, float]:
        """(kind code, start, end, ramp, period, duty): what the laws take."""
        return (float(PROFILE_KINDS[self.kind]), self.start_s, self.end_s, self.ramp_s, self.period_s, self.duty)


PROFILE_KINDS = {"step": 0, "ramp": 1, "intermittent": 2}


@law
def profile_level(kind: float, start: float, end: float, ramp: float, period: float, duty: float, t: float) -> float:
    """The fraction of a fault applied at t [s]: 0 outside [start, end); step (kind 0) 1; ramp (1)
    from 0 to 1 over ``ramp`` s; intermittent (2) 1 for the first ``duty`` of each ``period``."""
    if t < start or t >= end:
        return 0.0
    if kind == 0:
        return 1.0
    if kind == 1:
        x = (t - start) / ramp
        return 1.0 if x >= 1.0 else x
    phase = ((t - start) % period) / period  # t >= start here: the same as fmod (numba has no math.fmod)
    return 1.0 if phase < duty else 0.0


@law
def rotor_effects(t: float, F: Any) -> tuple[tuple[float, float, float, float], tuple[float, float, float, float],
                                             tuple[float, float, float, float]]:
    """(effectiveness, bias [N], stuck thrust [N], -1 = not stuck) of the four rotors at t from the
    fault rows F: (rotor index 0..3, effectiveness, bias, stuck (-1: none), off (0/1), kind, start,
    end, ramp, period, duty) each. Faults on one rotor compose (effectiveness multiplies, bias adds)."""
    e0 = e1 = e2 = e3 = 1.0
    b0 = b1 = b2 = b3 = 0.0
    s0 = s1 = s2 = s3 = -1.0
    for j in range(len(F)):
        f = F[j]
        lev = profile_level(f[5], f[6], f[7], f[8], f[9], f[10], t)
        if lev <= 0.0:
            continue
        i = int(f[0])
        m = 1.0 - lev * (1.0 - f[1])
        b = lev * f[2]
        st = -1.0
        if lev >= 1.0:
            if f[4] > 0.5:
                st = 0.0
            elif f[3] >= 0.0:
                st = f[3]
        if i == 0:
            e0, b0, s0 = e0 * m, b0 + b, st if st >= 0.0 else s0
        elif i == 1:
            e1, b1, s1 = e1 * m, b1 + b, st if st >= 0.0 else s1
        elif i == 2:
            e2, b2, s2 = e2 * m, b2 + b, st if st >= 0.0 else s2
        else:
            e3, b3, s3 = e3 * m, b3 + b, st if st >= 0.0 else s3
    return (e0, e1, e2, e3), (b0, b1, b2, b3), (s0, s1, s2, s3)


@dataclass(frozen=True, slots=True)
class RotorFault:
    """A physical fault on one rotor (PX4 motor number 1..4).

    At profile level L: thrust = clip((1 - L*(1 - effectiveness)) * T + L*bias_n, 0, T_max).
    ``stuck_thrust_n`` and ``off`` are all-or-nothing: they act while the level is 1.
    """

    rotor: int
    effectiveness: float = 1.0
    bias_n: float = 0.0
    stuck_thrust_n: float | None = None
    off: bool = False
    profile: Profile = field(default_factory=Profile)

    def __post_init__(self) -> None:
        if not (isinstance(self.rotor, int) and 1 <= self.rotor <= 4):
            raise FaultError(f"unknown rotor {self.rotor!r}: a quad-X has rotors 1, 2, 3, 4")
        if not (0.0 <= self.effectiveness <= 1.0):
            raise FaultError(
                f"rotor {self.rotor} effectiveness must be in [0, 1] (1 = healthy), got {self.effectiveness}"
            )
        if not math.isfinite(self.bias_n):
            raise FaultError(f"rotor {self.rotor} bias must be finite, got {self.bias_n}")
        if self.stuck_thrust_n is not None and not (
            math.isfinite(self.stuck_thrust_n) and self.stuck_thrust_n >= 0.0
        ):
            raise FaultError(f"rotor {self.rotor} stuck thrust must be >= 0 N, got {self.stuck_thrust_n}")


@dataclass(frozen=True, slots=True)
class VirtualFault:
    """Spec Eq. (8) on the generalized inputs: u_f = rho*u + u_b, at profile level L:
    rho_eff = 1 - L*(1 - rho), u_b,eff = L*u_b. rho in (0, 1], u_b in N (U1) and N*m (U2..U4)."""

    rho: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    bias: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    profile: Profile = field(default_factory=Profile)

    def __post_init__(self) -> None:
        if len(self.rho) != 4 or len(self.bias) != 4:
            raise FaultError("a virtual-input fault needs 4 rho values and 4 bias values (U1..U4)")
        for i, r in enumerate(self.rho):
            if not (0.0 <= r <= 1.0):
                raise FaultError(f"rho[{i + 1}] (effectiveness of U{i + 1}) must be in [0, 1], got {r}")
        for i, b in enumerate(self.bias):
            if not math.isfinite(b):
                raise FaultError(f"bias[{i + 1}] must be finite, got {b}")


NO_ROTOR_EFFECT = ((1.0, 1.0, 1.0, 1.0), (0.0, 0.0, 0.0, 0.0), (-1.0, -1.0, -1.0, -1.0))
NO_VIRTUAL_EFFECT = ((1.0, 1.0, 1.0, 1.0), (0.0, 0.0, 0.0, 0.0))


class FaultSchedule:
    """All faults of a run. Evaluated by the plant once per step; changed by shells at run time.

    ``rotor_effects(t)`` returns (effectiveness[4], bias_n[4], stuck_n[4]) with stuck = -1 for
    "not stuck" and 0 for "off"; ``virtual_effects(t)`` returns (rho[4], u_b[4]).
    """

    def __init__(
        self, rotor: list[RotorFault] | None = None, virtual: list[VirtualFault] | None = None
    ) -> None:
        self.rotor: list[RotorFault] = list(rotor or [])
        self.virtual: list[VirtualFault] = list(virtual or [])

    def add(self, fault: RotorFault | VirtualFault) -> None:
        if isinstance(fault, RotorFault):
            self.rotor.append(fault)
        elif isinstance(fault, VirtualFault):
            self.virtual.append(fault)
        else:
            raise FaultError(f"not a fault: {fault!r}")

    def clear(self, rotor: int | None = None) -> None:
        """Remove every fault, or only those on one rotor."""
        if rotor is None:
            self.rotor.clear()
            self.virtual.clear()
            return
        if not (isinstance(rotor, int) and 1 <= rotor <= 4):
            raise FaultError(f"unknown rotor {rotor!r}: a quad-X has rotors 1, 2, 3, 4")
        self.rotor = [f for f in self.rotor if f.rotor != rotor]

    def replace_rotor(self, fault: RotorFault) -> None:
        """Run-time injection: the new fault replaces whatever that rotor had."""
        self.clear(fault.rotor)
        self.rotor.append(fault)

    @property
    def empty(self) -> bool:
        return not self.rotor and not self.virtual

    def rotor_effects(
        self, t: float
    ) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
        if not self.rotor:
            return NO_ROTOR_EFFECT
        return rotor_effects(t, self.rotor_rows())

    def rotor_rows(self) -> tuple[tuple[float, ...], ...]:
        """The rotor faults as the ``rotor_effects`` law's rows (kept while the list is unchanged)."""
        key = tuple(map(id, self.rotor))
        if getattr(self, "_rows_key", None) != key:
            self._rows = tuple(
                (float(f.rotor - 1), f.effectiveness, f.bias_n,
                 -1.0 if f.stuck_thrust_n is None else f.stuck_thrust_n, 1.0 if f.off else 0.0, *f.profile.row())
                for f in self.rotor)
            self._rows_key = key
        return self._rows

    def virtual_effects(self, t: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
        if not self.virtual:
            return NO_VIRTUAL_EFFECT
        rho = [1.0, 1.0, 1.0, 1.0]
        ub = [0.0, 0.0, 0.0, 0.0]
        for f in self.virtual:
            lev = f.profile.level(t)
            if lev <= 0.0:
                continue
            for i in range(4):
                rho[i] *= 1.0 - lev * (1.0 - f.rho[i])
                ub[i] += lev * f.bias[i]
        return tuple(rho), tuple(ub)
