"""Vehicle file loading and validation."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from companion.config import ConfigError
from companion.vehicle import DEFAULT_VEHICLE, load_vehicle

BASE = DEFAULT_VEHICLE.read_text()


def test_default_vehicle_values() -> None:
    v = load_vehicle()
    assert v.total_mass_kg == pytest.approx(2.0)
    assert v.inertia_diag_kg_m2 == (0.05, 0.05, 0.09)
    assert [r.number for r in v.rotors.rotors] == [1, 2, 3, 4]
    assert [r.spin for r in v.rotors.rotors] == ["ccw", "ccw", "cw", "cw"]
    # PX4 quad-X: 1 front-right, 2 rear-left, 3 front-left, 4 rear-right (FLU: y left)
    signs = [(r.position_m[0] > 0, r.position_m[1] > 0) for r in v.rotors.rotors]
    assert signs == [(True, False), (False, True), (True, True), (False, False)]
    assert v.rotors.max_thrust_n == 10.0
    assert v.rotors.motor_time_constant_s == 0.03
    assert v.arm.links[0].inertia_kg_m2 == pytest.approx(0.1 * 0.2**2 / 12, rel=1e-6)


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "v.toml"
    p.write_text(text)
    return p


def sub(pattern: str, repl: str, count: int = 1) -> str:
    out, n = re.subn(pattern, repl, BASE, count=count, flags=re.M)
    assert n, pattern
    return out


@pytest.mark.parametrize(
    "text, key, expected",
    [
        (sub(r"^mass_kg = 1.8.*$", "mass_kg = -1.8"), "body.mass_kg", "positive"),
        (sub(r"^mass_kg = 1.8.*$", 'mass_kg = "heavy"'), "body.mass_kg", "a number"),
        (sub(r"^mass_kg = 1.8.*$", ""), "body.mass_kg", "key is missing"),
        (sub(r"^inertia_kg_m2 = .*$", "inertia_kg_m2 = [0.05, -0.05, 0.09]"), "body.inertia_kg_m2[1]",
         "positive"),
        (sub(r"^inertia_kg_m2 = .*$",
             "inertia_kg_m2 = [[0.05, 0.1, 0.0], [0.1, 0.05, 0.0], [0.0, 0.0, 0.09]]"),
         "body.inertia_kg_m2", "positive-definite"),
        (sub(r"^inertia_kg_m2 = .*$",
             "inertia_kg_m2 = [[0.05, 0.01, 0.0], [0.0, 0.05, 0.0], [0.0, 0.0, 0.09]]"),
         "body.inertia_kg_m2", "symmetric"),
        (sub(r"^thr_mdl_fac = 0.0.*$", "thr_mdl_fac = 1.5"), "rotors.thr_mdl_fac", "<= 1"),
        (sub(r"^spin = \"ccw\"", 'spin = "up"'), "rotors.rotor[0].spin", "one of"),
        (sub(r"^number = 4", "number = 3"), "rotors.rotor", "each once"),
        (sub(r"^max_thrust_n = 10.0.*$", "max_thrust_n = 4.0"), "rotors.max_thrust_n",
         "more total thrust than the weight"),
        (sub(r"^mass_kg = 0.10", "mass_kg = 0.0"), "arm.link[0].mass_kg", "positive"),
        (sub(r"^com_m = 0.10", "com_m = 0.5"), "arm.link[0].com_m", "<= 0.2"),
        (sub(r"^coupling = .*$", 'coupling = "glued"'), "arm.coupling", "one of"),
        (sub(r"^mode = .*$", 'mode = "dance"'), "arm.motion.mode", "one of"),
        (sub(r"^\[body\]", "[body]\nmass_gk = 1.0"), "body.mass_gk", "a known key"),
        (BASE + "\n[extra]\n", "extra", "a known key"),
    ],
)
def test_invalid_vehicle_files_name_file_key_and_rule(tmp_path: Path, text: str, key: str,
                                                     expected: str) -> None:
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as err:
        load_vehicle(path)
    assert err.value.key == key
    assert expected in err.value.expected
    assert str(path) in str(err.value)


def test_missing_and_malformed_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not found"):
        load_vehicle(tmp_path / "nope.toml")
    with pytest.raises(ConfigError, match="valid TOML"):
        load_vehicle(write(tmp_path, "[body\nmass_kg = 1"))
