"""Gains from the vehicle file: airframe-free gain files derived per vehicle, the
rules checked on the derived values, and ``companion gains show``."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from companion.cli import main as companion_main
from companion.config import ConfigError
from companion.control.derive import RateLoop, for_vehicle, rate_loop_crossover_rad_s, shipped_rate_loop
from companion.control.factory import make_controller
from companion.control.gains import CONTROLLERS_DIR, FtcGains, PidGains, load_gains
from companion.control.pid import PidController
from companion.control.rates import rates_stage_for
from companion.vehicle import DEFAULT_VEHICLE, VehicleModel, load_vehicle


def _heavy(tmp_path: Path) -> Path:
    """The heavier vehicle: body 2.4 kg, first link 0.25 kg x 0.30 m, 14 N rotors."""
    s = DEFAULT_VEHICLE.read_text().replace("mass_kg = 1.8 ", "mass_kg = 2.4 ", 1)
    s = s.replace("max_thrust_n = 10.0", "max_thrust_n = 14.0", 1)
    i = s.index("[[arm.link]]")
    j = s.index("[[arm.link]]", i + 5)
    link = (s[i:j].replace("mass_kg = 0.10", "mass_kg = 0.25").replace("length_m = 0.20", "length_m = 0.30")
            .replace("com_m = 0.10", "com_m = 0.15")
            .replace("inertia_kg_m2 = 3.3333333e-4", "inertia_kg_m2 = 1.875e-3"))
    p = tmp_path / "heavy.toml"
    p.write_text(s[:i] + link + s[j:])
    return p


def test_rate_loop_crossover_is_the_specs_28_rad_s_on_the_default_vehicle(vehicle: VehicleModel) -> None:
    w = rate_loop_crossover_rad_s(vehicle, shipped_rate_loop())
    # docs/design/control.md 2.6: b = 93.9 rad/s^2, P = 0.4, tau_m = 30 ms -> w_L = 28 rad/s (roll, pitch)
    assert w[0] == pytest.approx(28.53, abs=0.01) and w[1] == w[0]
    b, tau = 93.9, 0.03
    assert w[0] == pytest.approx(b * 0.4 / math.sqrt(1.0 + (tau * w[0]) ** 2), rel=2e-3)


def test_shipped_airframe_free_files_reproduce_their_absolute_gains_on_the_default_vehicle(
        vehicle: VehicleModel) -> None:
    pid = for_vehicle(load_gains(CONTROLLERS_DIR / "torque/pid_slow_motors.toml"), vehicle)
    assert isinstance(pid, PidGains) and pid.derived_for == vehicle.name
    assert pid.kp_position == pytest.approx((80.0,) * 3, abs=1e-3)
    assert pid.kd_position == pytest.approx((26.0,) * 3, abs=1e-3)
    assert pid.ki_position == pytest.approx((3.0,) * 3, abs=1e-6)
    assert pid.kp_attitude == pytest.approx((11.0, 11.0, 22.5), abs=1e-4)
    assert pid.kd_attitude == pytest.approx((6.0, 6.0, 13.4), abs=1e-4)
    ftc = for_vehicle(load_gains(CONTROLLERS_DIR / "rates/ftc_thrust_axis_eso.toml"), vehicle)
    assert isinstance(ftc, FtcGains)
    assert ftc.position_adaptation.bias_max == pytest.approx(10.0, abs=1e-4)
    assert ftc.attitude_adaptation.bias_max == pytest.approx(1.0, abs=1e-5)
    assert rates_stage_for(ftc).c1 == pytest.approx((8.0, 8.0, 2.8), abs=1e-4)


def test_derived_gains_follow_the_vehicle(tmp_path: Path, vehicle: VehicleModel) -> None:
    heavy = load_vehicle(_heavy(tmp_path))
    assert heavy.total_mass_kg == pytest.approx(2.75)
    g = load_gains(CONTROLLERS_DIR / "rates/pid_paper_c1_8.toml")
    d = for_vehicle(g, heavy)
    assert isinstance(d, PidGains)
    assert d.kp_position[0] == pytest.approx(2.75 * 6.3245553**2, rel=1e-9)  # 110 N/m
    w = rate_loop_crossover_rad_s(heavy, shipped_rate_loop())
    assert rates_stage_for(d).c1[0] == pytest.approx(0.280428 * w[0], rel=1e-9)
    assert w[0] > 29.0  # 14 N rotors outgrow the heavier arm's inertia: a faster rate loop
    # a slower autopilot rate loop (P = 0.2) gives a smaller c1
    slow = rates_stage_for(g, vehicle, RateLoop((0.2, 0.2, 0.3), (1.0, 1.0, 1.0), "test"))
    assert slow.c1[0] < 0.7 * rates_stage_for(g, vehicle).c1[0]


@pytest.mark.parametrize("table, body, key, words", [
    ("[position]", "omega_n_rad_s = 2.0\nzeta = 0.5\nki_per_s3 = 9.0", "position.ki_per_s3", "Hurwitz"),
    ("[rates]", "c1_fraction = 0.5", "rates.c1_fraction", "0.4"),
    ("[rates]", "c1_fraction = 0.3\nc1 = 8.0", "rates.c1_fraction", "not both"),
    ("[position]", "kp = 80.0\nkd = 26.0\nki = 3.0\nzeta = 1.0", "position.kp", "known key"),
])
def test_airframe_free_rules_name_file_key_and_rule(tmp_path: Path, vehicle: VehicleModel, table: str, body: str,
                                                    key: str, words: str) -> None:
    text = (CONTROLLERS_DIR / "rates/pid_paper_c1_8.toml").read_text()
    start = text.index(table)
    end = text.find("\n[", start + 1)
    f = tmp_path / "bad.toml"
    f.write_text(text[:start] + f"{table}\n{body}\n" + (text[end:] if end >= 0 else ""))
    with pytest.raises(ConfigError) as exc:
        make_controller(load_gains(f), vehicle)
    msg = str(exc.value)
    assert str(f) in msg and key.split(".")[0] in msg and words in msg, msg


def test_both_bias_max_and_its_fraction_are_refused(tmp_path: Path) -> None:
    text = (CONTROLLERS_DIR / "rates/ftc_thrust_axis_eso.toml").read_text()
    f = tmp_path / "bad.toml"
    f.write_text(text.replace("bias_max_fraction = 0.509684", "bias_max_fraction = 0.5\nbias_max = 10.0", 1))
    with pytest.raises(ConfigError, match=r"position\.adaptation\.bias_max_fraction.*not both"):
        load_gains(f)


def test_no_controller_takes_gains_that_still_need_the_vehicle(vehicle: VehicleModel) -> None:
    g = load_gains(CONTROLLERS_DIR / "rates/pid_paper_c1_8.toml")
    assert isinstance(g, PidGains) and g.needs_vehicle and g.kp_position == (0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="not yet derived"):
        PidController(g, vehicle)
    with pytest.raises(ValueError, match="pass the vehicle"):
        rates_stage_for(g)
    assert not load_gains(CONTROLLERS_DIR / "paper/pid.toml").needs_vehicle  # the paper's absolute gains


def test_gains_show_prints_the_derived_gains_and_the_rules(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    heavy = _heavy(tmp_path)
    assert companion_main(["gains", "show", "--gains", str(CONTROLLERS_DIR / "rates/pid_paper_c1_8.toml"), "--vehicle",
                           str(heavy), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    rows = {r["key"]: r for r in out["rows"]}
    assert rows["position.kp"]["value"] == "[110, 110, 110] N/m" and rows["position.kp"]["from"] == "m w^2"
    assert rows["rates.c1"]["value"].startswith("[8.7")
    assert companion_main(["gains", "show", "--gains", str(CONTROLLERS_DIR / "paper/pid.toml")]) == 0
    text = capsys.readouterr().out
    assert "absolute" in text and "[rates path]" in text and "above 0.4 w_L = 11.4" in text
