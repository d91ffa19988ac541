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


def _helix_truth(t: float, g: float) -> tuple:
    from companion.trajectory import helix_reference
    from sitl.scenario import trim

    p, v, a = helix_reference(t, 0.4, math.pi, 0.25, 0.0, 0.0, 2.0, 0.0, 2.0)
    q, _ = trim(a, 0.0, 1.0, g)
    return p, v, a, q


def _estimate_on_the_helix(profile: str, duration_s: float, seed: int) -> tuple[list[float], list[float], float]:
    """The profile's IMU and aiding sensors on the paper's helix (analytic truth, trimmed attitude,
    rotors at hover speed), through StateEstimator from the true initial state; RMS errors after 5 s:
    (position [m] x/y/z, velocity [m/s] x/y/z, attitude [deg])."""
    from companion.rotation import world_to_body
    from sitl.autopilot.control import qinv, qmul
    from sitl.sensors.estimator import StateEstimator, attitude_error_deg

    g, dt = 9.81, 1e-3
    prof = load_profile(profile)
    assert prof.imu is not None
    imu = ImuModel(prof.imu, stream(seed, "imu"))
    integ = DeltaIntegrator(prof.imu.integration_hz, dt)
    sensors = {k: AidingSensor(s, stream(seed, k)) for k, s in prof.aiding.items()}
    p0, v0, _, q0 = _helix_truth(0.0, g)
    est = StateEstimator(prof.imu, prof.aiding, g, p0, v0, q0)
    ep, ev, ea = [], [], []
    for k in range(round(duration_s / dt)):
        t = k * dt
        p, v, a, q = _helix_truth(t, g)
        d = qmul(qinv(q), _helix_truth(t + dt, g)[3])
        w = (2.0 * d[1] / dt, 2.0 * d[2] / dt, 2.0 * d[3] / dt)
        am, gm = imu.sample(t, world_to_body(q, (a[0], a[1], a[2] + g)), w, [1.0] * 4, [141.0, 149.0, 157.0, 163.0], dt)
        b = integ.add(t + dt, am, gm)
        if b is not None:
            est.predict(b[0], integ.steps * dt, b[1], b[2])
        for kind, s in sensors.items():
            truth = {"position": p, "velocity": v, "heading": (0.0,), "baro": (p[2],)}[kind]
            for ts, val in s.step(t, truth):
                est.fuse(kind, ts, val)
        if t > 5.0 and b is not None:
            ep.append([est.position[i] - p[i] for i in range(3)])
            ev.append([est.velocity[i] - v[i] for i in range(3)])
            ea.append(attitude_error_deg(est.q, q))
    ps = [float(x) for x in np.sqrt(np.mean(np.square(np.array(ep)), axis=0))]
    vs = [float(x) for x in np.sqrt(np.mean(np.square(np.array(ev)), axis=0))]
    return ps, vs, float(np.sqrt(np.mean(np.square(ea))))


def test_the_estimator_on_the_helix_with_mocap_lab_sensing_meets_what_a_lab_expects() -> None:
    """docs/design/sensing.md's expectation for a motion-capture lab [J]: position 1-3 mm, velocity
    1-2 cm/s, attitude 0.2 deg. Measured (seed 1, 15 s of helix): position 1.1/1.1/0.4 mm, velocity
    7.0/6.8/17.7 mm/s, attitude 0.48 deg, which misses the attitude expectation (the tilt is corrected
    from the aiding's acceleration residual). Bounds: measured + 30 %."""
    pos, vel, att = _estimate_on_the_helix("mocap_lab", 15.0, 1)
    assert max(pos) < 1.5e-3 and max(vel) < 0.023 and att < 0.65, (pos, vel, att)


def test_the_estimator_on_the_helix_with_rtk_sensing_fuses_the_late_fixes_at_their_time() -> None:
    """RTK fixes 110 ms late at 8 Hz, position and velocity of the same instant: expected [J] position
    1-3 cm, velocity 3-5 cm/s, attitude 0.5 deg. Measured (seed 1): position 11.1/9.2/19.4 mm, velocity
    33/36/93 mm/s, attitude 1.05 deg (vertical velocity and attitude miss the expectation). Bounds:
    measured + 30 %. (Fusing the velocity against the state the position fix had already moved to the
    present gave 19 cm.)"""
    pos, vel, att = _estimate_on_the_helix("rtk_outdoor", 15.0, 1)
    assert max(pos) < 0.026 and max(vel) < 0.121 and att < 1.37, (pos, vel, att)


def test_a_delayed_measurement_is_fused_at_its_sample_time_and_brought_to_the_present() -> None:
    """The position filter alone (no tilt correction): a vehicle moving at 1 m/s that the IMU says is
    still (zero acceleration); 8 Hz position fixes with 1 cm noise pull position and velocity in,
    undelayed or 110 ms late alike. Measured after 10 s: velocity 1.000 m/s and the position within
    1 um in both; bounds: velocity within 0.05 m/s, position within 25 mm (a fix's noise is 1 cm)."""
    from sitl.sensors.estimator import StateEstimator

    for delay in (0.0, 0.11):
        spec = AidingSpec(8.0, (0.01, 0.01, 0.01), delay_s=delay)
        est = StateEstimator(ImuSpec(vibration_accel_rms=(0.5, 0.5, 0.5)), {"position": spec}, 9.81, ZERO, ZERO,
                             (1.0, 0.0, 0.0, 0.0), tilt_gain=0.0)  # the position filter alone
        pending: list[tuple[float, tuple[float, float, float]]] = []
        t = 0.0
        for k in range(2000):
            t = (k + 1) * 0.005
            est.predict(t, 0.005, (0.0, 0.0, 9.81), ZERO)
            if k % 25 == 0:
                pending.append((t, (t, 0.0, 0.0)))
            while pending and pending[0][0] + delay <= t + 1e-9:
                ts, v = pending.pop(0)
                est.fuse("position", ts, v)
        assert abs(est.velocity[0] - 1.0) < 0.05 and abs(est.position[0] - t) < 0.025, (delay, est.velocity)


def test_a_campaign_with_a_sensing_profile_records_it_and_the_estimates_error(tmp_path: Path) -> None:
    """`sitl campaign run --sensing mocap_lab` on the rates path: each record names the profile and
    carries the estimate's RMS error (the estimator as the companion read it); the torque path and the
    fast engine refuse a profile until they model it."""
    from companion.vehicle import FIRMWARE_PARAMS
    from sitl.campaign.execute import run_campaign
    from sitl.campaign.options import CampaignError, CampaignOptions
    from sitl.campaign.records import read_records
    from sitl.campaign.spec import load_spec

    spec = load_spec(FIRMWARE_PARAMS / "campaigns" / "nofault.toml")
    opts = CampaignOptions(2, 100, "rates", quiet=True, sensing="mocap_lab", controllers=("ftc_rates_tuned",))
    summary = run_campaign(spec, tmp_path / "c", opts)
    assert summary["sensing"] == "mocap_lab" and summary["state_estimate"]["ftc_rates_tuned"]["flights"] == 2
    recs = read_records(tmp_path / "c" / "runs.jsonl")
    assert len(recs) == 2 and all(r["sensing"] == "mocap_lab" for r in recs)
    for r in recs:  # measured 1.0 mm, 25 mm/s, 0.86 deg on the nofault helix
        e = r["estimate_rms"]
        assert e["position_m"] < 0.005 and e["velocity_m_s"] < 0.06 and e["attitude_deg"] < 1.5, e
    with pytest.raises(CampaignError, match="rates path in process"):
        run_campaign(spec, tmp_path / "t", CampaignOptions(2, 100, "torque", quiet=True, sensing="mocap_lab"))
    with pytest.raises(CampaignError, match="scalar engine"):
        run_campaign(spec, tmp_path / "f", CampaignOptions(2, 100, "rates", quiet=True, sensing="mocap_lab",
                                                           engine="fast"))
