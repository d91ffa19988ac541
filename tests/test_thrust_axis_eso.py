"""docs/design/control.md 2.6.1's thrust-axis ESO (``[position.eso] form = "thrust_axis"``) and the gain files'
``[rates]`` attitude stage."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from companion.config import ConfigError
from companion.control.derive import for_vehicle
from companion.control.ftc import BacksteppingNtsmController
from companion.control.gains import CONTROLLERS_DIR, FtcGains, load_gains
from companion.control.rates import FTC_RATES, PID_RATES, rates_stage_for
from companion.vehicle import VehicleModel


def test_estimates_a_thrust_loss_along_a_turning_tilted_body_axis(vehicle: VehicleModel) -> None:
    """A point mass whose thrust axis is tilted 22 deg and turns at pi rad/s (the helix): the rotors
    give 3 N less than commanded. The scalar estimate must find -3 N; a world-frame ESO would see a
    0.5 m/s^2 sinusoid on each horizontal axis instead."""
    g = for_vehicle(load_gains(CONTROLLERS_DIR / "rates/ftc_thrust_axis_eso.toml"), vehicle)
    assert isinstance(g, FtcGains)
    ctrl = BacksteppingNtsmController(g, vehicle)
    assert ctrl.thrust_axis
    m, grav, dt = vehicle.total_mass_kg, vehicle.gravity_m_s2, 0.004
    tilt = math.radians(22.0)
    p, v = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
    ctrl.ta_z1, ctrl.ta_z2 = list(p), list(v)
    commanded = m * grav / math.cos(tilt)
    est = []
    for k in range(1500):  # 6 s
        psi = math.pi * k * dt
        bz = (math.sin(tilt) * math.cos(psi), math.sin(tilt) * math.sin(psi), math.cos(tilt))
        ctrl._thrust_axis_eso((p[0], p[1], p[2]), bz, commanded, dt)
        a = [(commanded - 3.0) / m * bz[i] - (grav if i == 2 else 0.0) for i in range(3)]
        for i in range(3):
            p[i] += dt * v[i] + 0.5 * dt * dt * a[i]
            v[i] += dt * a[i]
        est.append(ctrl.dT_hat)
    # measured: -2.93 N at 1 s, within 0.013 N of -3 N from 1.5 s on
    assert max(abs(x + 3.0) for x in est[375:]) < 0.02


def test_the_gain_files_rates_table_sets_the_attitude_stage(vehicle: VehicleModel) -> None:
    ta = load_gains(CONTROLLERS_DIR / "rates/ftc_thrust_axis_eso.toml")  # c1 as 0.280428 w_L: 8.0 on this vehicle
    assert rates_stage_for(ta, vehicle).c1 == pytest.approx((8.0, 8.0, 2.8), abs=1e-4)
    assert rates_stage_for(ta, vehicle).k1 == (0.5, 0.5, 0.2)
    pid8 = load_gains(CONTROLLERS_DIR / "rates/pid_paper_c1_8.toml")
    assert rates_stage_for(pid8, vehicle).c1 == pytest.approx((8.0, 8.0, 2.8), abs=1e-4)
    assert rates_stage_for(pid8, vehicle).k1 == (0.0, 0.0, 0.0)
    # without the table: the shipped stages (c1 = 16)
    assert rates_stage_for(load_gains(CONTROLLERS_DIR / "rates/ftc_world_eso.toml")) == FTC_RATES
    assert rates_stage_for(load_gains(CONTROLLERS_DIR / "paper/pid.toml")) == PID_RATES


@pytest.mark.parametrize(("edit", "key"), [
    (('c1_fraction = 0.280428  # roll/pitch c1 = 0.28 w_L: 8.0 1/s on the default vehicle '
      '(docs/design/control.md 2.6: <= 0.4)\n'
      'c1_yaw = 2.8            # 1/s', 'c1 = [80.0, 8.0, 2.8]'), "rates.c1[0]"),
    (('c1_fraction = 0.280428', 'c1_fraction = 0.5'), "rates.c1_fraction"),
    (('form = "thrust_axis"', 'form = "body"'), "position.eso.form"),
    (('k1 = [0.5, 0.5, 0.2]\n', 'k1 = [0.5, 0.5, 0.2]\nlambda = 0.7\n'), "rates.lambda"),
])
def test_bad_rates_or_eso_form_names_the_key(tmp_path: Path, edit: tuple[str, str], key: str) -> None:
    text = (CONTROLLERS_DIR / "rates/ftc_thrust_axis_eso.toml").read_text()
    assert edit[0] in text
    p = tmp_path / "g.toml"
    p.write_text(text.replace(edit[0], edit[1]))
    with pytest.raises(ConfigError) as exc:
        load_gains(p)
    assert exc.value.key == key


def test_attitude_eso_has_no_form_key(tmp_path: Path) -> None:
    text = (CONTROLLERS_DIR / "rates/ftc_thrust_axis_eso.toml").read_text()
    p = tmp_path / "g.toml"
    p.write_text(text.replace("[attitude.eso]\n", '[attitude.eso]\nform = "thrust_axis"\n'))
    with pytest.raises(ConfigError, match="unknown key") as exc:
        load_gains(p)
    assert exc.value.key == "attitude.eso.form"
