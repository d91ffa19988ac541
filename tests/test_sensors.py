"""The sensor models (sitl/sensors/) against their formulas, and the sensing profiles' files."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from companion.config import ConfigError
from sitl.sensors.aiding import AidingSensor, AidingSpec
from sitl.sensors.imu import DeltaIntegrator, ImuModel, ImuSpec
from sitl.sensors.noise import gauss_markov_phi, gauss_markov_step, quantise, stream, stream_seed, white_std
from sitl.sensors.profiles import SENSING_DIR, load_profile

ZERO = (0.0, 0.0, 0.0)


def test_white_noise_standard_deviation_is_the_density_over_the_root_of_the_step() -> None:
    """6.9e-4 m/s^2/sqrt(Hz) at 1 kHz: 0.0218 m/s^2 per sample; 200,000 draws within 1 %."""
    sd = white_std(6.9e-4, 1e-3)
    assert sd == pytest.approx(6.9e-4 / math.sqrt(1e-3))
    x = stream(1, "test").standard_normal(200_000) * sd
    assert float(np.std(x)) == pytest.approx(sd, rel=0.01)


def test_gauss_markov_has_its_stationary_variance_and_decays_as_exp_minus_t_over_tau() -> None:
    """sigma 0.5, tau 0.2 s at 1 kHz over 400 s: the standard deviation within 5 % of sigma and the
    autocorrelation one tau apart within 0.05 of 1/e (the estimates' own spread at this length)."""
    rng = stream(2, "gm")
    phi, b = gauss_markov_phi(1e-3, 0.2), 0.0
    xs = np.empty(400_000)
    for k, w in enumerate(rng.standard_normal(400_000)):
        b = gauss_markov_step(b, phi, 0.5, float(w))
        xs[k] = b
    assert float(np.std(xs)) == pytest.approx(0.5, rel=0.05)
    lag = 200
    r = float(np.corrcoef(xs[:-lag], xs[lag:])[0, 1])
    assert r == pytest.approx(math.exp(-1.0), abs=0.05)
    assert gauss_markov_phi(1e-3, 0.0) == 0.0  # tau 0: white


def test_quantisation_rounds_to_the_step_and_clips_at_full_scale() -> None:
    assert quantise(0.0071, 0.005, 0.0) == pytest.approx(0.005)
    assert quantise(0.0076, 0.005, 0.0) == pytest.approx(0.01)
    assert quantise(-0.0076, 0.005, 0.0) == pytest.approx(-0.01)
    assert quantise(200.0, 0.0, 156.9) == 156.9 and quantise(-200.0, 0.00479, 156.9) == pytest.approx(-156.9, abs=0.003)
    assert quantise(1.234, 0.0, 0.0) == 1.234


def test_the_200_hz_integration_averages_five_1_khz_samples_into_each_bin() -> None:
    """IMU_INTEG_RATE 200 Hz on 1 ms steps: a bin every 5 samples, its mean; a ramp's bin reads its middle."""
    integ = DeltaIntegrator(200.0, 1e-3)
    assert integ.steps == 5
    out = [integ.add(k * 1e-3, (float(k), 0.0, 0.0), (0.0, 0.0, 2.0 * k)) for k in range(1, 11)]
    bins = [b for b in out if b is not None]
    assert [b[0] for b in bins] == pytest.approx([0.005, 0.010])
    assert bins[0][1][0] == pytest.approx(3.0) and bins[1][1][0] == pytest.approx(8.0)
    assert bins[1][2][2] == pytest.approx(16.0)


def test_the_imus_white_noise_after_the_200_hz_average_is_the_density_times_root_200() -> None:
    """Only white noise: the standard deviation of the 200 Hz bins is density sqrt(200 Hz) (five
    1 kHz samples averaged), 6.9e-4 -> 0.00976 m/s^2; within 3 % over 40 s."""
    imu = ImuModel(ImuSpec(accel_density=6.9e-4, gyro_density=4.9e-5), stream(3, "imu"))
    integ = DeltaIntegrator(200.0, 1e-3)
    ax, gz = [], []
    for k in range(40_000):
        a, g = imu.sample(k * 1e-3, (0.0, 0.0, 9.81), ZERO, [1.0] * 4, [150.0] * 4, 1e-3)
        b = integ.add((k + 1) * 1e-3, a, g)
        if b is not None:
            ax.append(b[1][0])
            gz.append(b[2][2])
    assert float(np.std(ax)) == pytest.approx(6.9e-4 * math.sqrt(200.0), rel=0.03)
    assert float(np.std(gz)) == pytest.approx(4.9e-5 * math.sqrt(200.0), rel=0.03)


def test_vibration_has_the_profiles_rms_at_hover_and_grows_with_the_square_of_rotor_speed() -> None:
    """Four rotors at slightly different blade-pass frequencies (so their sinusoids do not beat in step):
    RMS 1.0 m/s^2 on z at hover speed, 1.21 at 1.1 x hover; within 3 % over 20 s at 1 kHz."""
    for ratio, want in ((1.0, 1.0), (1.1, 1.21)):
        imu = ImuModel(ImuSpec(vibration_accel_rms=(0.5, 0.5, 1.0)), stream(4, "imu"))
        z = [imu.sample(k * 1e-3, ZERO, ZERO, [ratio] * 4, [141.0, 149.0, 157.0, 163.0], 1e-3)[0][2]
             for k in range(20_000)]
        assert math.sqrt(float(np.mean(np.square(z)))) == pytest.approx(want, rel=0.03)


def test_the_turn_on_bias_is_drawn_once_per_run_and_paired_runs_draw_the_same() -> None:
    spec = ImuSpec(accel_turn_on_bias=0.196, gyro_turn_on_bias=0.0087)
    a = ImuModel(spec, stream(7, "imu"))
    b = ImuModel(spec, stream(7, "imu"))  # the same run flown by another controller
    c = ImuModel(spec, stream(8, "imu"))
    assert a.accel_bias0 == b.accel_bias0 and a.gyro_bias0 == b.gyro_bias0
    assert a.accel_bias0 != c.accel_bias0
    s1 = a.sample(0.0, (0.0, 0.0, 9.81), ZERO, [1.0] * 4, [150.0] * 4, 1e-3)
    s2 = b.sample(0.0, (0.0, 0.0, 9.81), ZERO, [1.0] * 4, [150.0] * 4, 1e-3)
    assert s1 == s2
    assert stream_seed(7, "imu") != stream_seed(7, "position")


def test_an_aiding_sensor_samples_at_its_rate_and_delivers_after_its_delay() -> None:
    """120 Hz, 10 ms: 120 measurements a second (on 1 ms steps: every 8 or 9 ms), each arriving 10 ms
    after its sample time; a step in the truth shows 10-18 ms after it (the delay plus up to one period)."""
    sensor = AidingSensor(AidingSpec(120.0, (0.0, 0.0, 0.0), delay_s=0.010), stream(5, "position"))
    got: list[tuple[float, float, tuple[float, ...]]] = []
    for k in range(1000):
        t = k * 1e-3
        truth = (1.0 if t >= 0.5 else 0.0, 0.0, 0.0)
        got += [(t, ts, v) for ts, v in sensor.step(t, truth)]
    assert 118 <= len(got) <= 121
    assert all(arrive - ts == pytest.approx(0.010, abs=1e-6) for arrive, ts, _ in got)
    first = next(arrive for arrive, _, v in got if v[0] == 1.0)
    assert 0.510 - 1e-9 <= first <= 0.519


def test_an_aiding_sensors_noise_has_its_white_and_gauss_markov_parts() -> None:
    """GNSS-like: 8 Hz, white 0.1 m, drift 0.5 m with tau 30 s; over 2 hours the error's standard
    deviation is sqrt(0.1^2 + 0.5^2) = 0.51 m within 10 % (the drift's own spread at this length)."""
    sensor = AidingSensor(AidingSpec(8.0, (0.1,), (0.5,), 30.0), stream(6, "position"))
    errs = []
    for k in range(8 * 7200):
        errs += [v[0] for _, v in sensor.step(k / 8.0, (0.0,))]
    assert float(np.std(errs)) == pytest.approx(math.hypot(0.1, 0.5), rel=0.10)


def test_every_shipped_profile_loads_and_ideal_is_the_true_state() -> None:
    names = sorted(p.stem for p in SENSING_DIR.glob("*.toml"))
    assert names == ["gps_outdoor", "ideal", "mocap_lab", "rtk_outdoor"]
    profiles = {n: load_profile(n) for n in names}
    assert profiles["ideal"].ideal and not profiles["mocap_lab"].ideal
    lab = profiles["mocap_lab"]
    assert lab.imu is not None and lab.aiding["position"].rate_hz == 120.0 and lab.motor_command_steps == 2000
    assert profiles["gps_outdoor"].aiding["position"].gm_sigma == (0.5, 0.5, 0.75)


def test_a_bad_profile_names_the_file_the_key_and_what_was_expected(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('[profile]\nname = "bad"\n[imu]\naccel_density = -1.0\n')
    with pytest.raises(ConfigError) as e:
        load_profile(bad)
    assert "bad.toml" in str(e.value) and "accel_density" in str(e.value)
    bad.write_text('[profile]\nname = "bad"\n[position]\nrate_hz = 50.0\nwhite_sigma = [0.1, 0.1]\n')
    with pytest.raises(ConfigError, match="white_sigma"):
        load_profile(bad)
    bad.write_text('[profile]\nname = "bad"\n[lidar]\nrate_hz = 10.0\n')
    with pytest.raises(ConfigError, match="lidar"):
        load_profile(bad)
    with pytest.raises(ConfigError, match="shipped profiles"):
        load_profile("no_such_profile")
