"""Sensing profiles as files (``firmware_params/sensing/NAME.toml``): the IMU, the aiding sensors
and the ESC telemetry a vehicle of that kind has, every number with its source or marked as a
judgement in the file. ``load_profile`` takes a name or a path and refuses a bad file naming the
file, the key and what was expected."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from companion.config import ConfigError, Table
from companion.vehicle import FIRMWARE_PARAMS
from sitl.sensors.aiding import AidingSpec
from sitl.sensors.imu import ImuSpec

SENSING_DIR = FIRMWARE_PARAMS / "sensing"
# the aiding tables a profile may have, and their components: position and velocity in the world frame
# (x, y, z), the heading (yaw), the barometric altitude
AIDING = {"position": 3, "velocity": 3, "heading": 1, "baro": 1}


@dataclass(frozen=True)
class EscTelemetrySpec:
    """ESC rpm telemetry: its rate and the quantisation of the rpm it reports (0: exact)."""

    rate_hz: float = 0.0  # 0: none
    rpm_relative_step: float = 0.0  # a relative step (DShot's 9-bit mantissa: <= 0.4 %)


@dataclass(frozen=True)
class SensingProfile:
    name: str
    source: str
    description: str
    imu: ImuSpec | None  # None: the true specific force and rates (the "ideal" profile)
    aiding: dict[str, AidingSpec]
    esc: EscTelemetrySpec
    motor_command_steps: int  # 0: continuous; DShot: 2000

    @property
    def ideal(self) -> bool:
        return self.imu is None and not self.aiding


def profile_path(name_or_path: str | Path) -> Path:
    """A shipped profile's file by name (``mocap_lab``), or the path given."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        return p
    q = SENSING_DIR / f"{name_or_path}.toml"
    if not q.exists():
        shipped = sorted(x.stem for x in SENSING_DIR.glob("*.toml"))
        raise ConfigError(q, "profile", f"a file or one of the shipped profiles ({', '.join(shipped)})",
                          str(name_or_path))
    return q


def load_profile(name_or_path: str | Path) -> SensingProfile:
    p = profile_path(name_or_path).resolve()
    root = Table.load(p)
    root.unknown_keys(["profile", "imu", *AIDING, "esc", "motor_command"])
    pt = root.table("profile")
    pt.unknown_keys(["name", "description"])
    imu = _imu(root.table("imu")) if root.has("imu") else None
    aiding = {k: _aiding(root.table(k), n) for k, n in AIDING.items() if root.has(k)}
    et = root.table("esc", optional=True)
    et.unknown_keys(["rate_hz", "rpm_relative_step"])
    esc = EscTelemetrySpec(et.number("rate_hz", 0.0, nonnegative=True, hi=10_000.0),
                           et.number("rpm_relative_step", 0.0, nonnegative=True, hi=0.1))
    mt = root.table("motor_command", optional=True)
    mt.unknown_keys(["steps"])
    return SensingProfile(pt.string("name", p.stem), str(p), pt.string("description", ""), imu, aiding, esc,
                          mt.integer("steps", 0, lo=0, hi=65_536))


def _imu(t: Table) -> ImuSpec:
    t.unknown_keys(list(ImuSpec.__dataclass_fields__))
    kw: dict[str, float | tuple[float, float, float]] = {}
    for name in ImuSpec.__dataclass_fields__:
        if not t.has(name):
            continue
        if name.startswith("vibration_"):
            v = t.vector(name, 3, nonnegative=True)
            kw[name] = (float(v[0]), float(v[1]), float(v[2]))
        elif name == "integration_hz":
            kw[name] = t.number(name, positive=True, hi=10_000.0)
        else:
            kw[name] = t.number(name, nonnegative=True)
    return ImuSpec(**kw)  # type: ignore[arg-type]


def _aiding(t: Table, n: int) -> AidingSpec:
    t.unknown_keys(["rate_hz", "white_sigma", "gm_sigma", "gm_tau_s", "delay_s"])
    white = t.vector("white_sigma", n, nonnegative=True, broadcast=True)
    gm = t.vector("gm_sigma", n, nonnegative=True, broadcast=True) if t.has("gm_sigma") else ()
    return AidingSpec(t.number("rate_hz", positive=True, hi=10_000.0), tuple(float(x) for x in white), gm,
                      t.number("gm_tau_s", 0.0, nonnegative=True), t.number("delay_s", 0.0, nonnegative=True, hi=5.0))
