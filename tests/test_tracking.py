"""The in-process tracking metrics (sitl/harness/experiment.py): the heading error beside the
position error, wrapped, over the metrics window only."""

from __future__ import annotations

import math

import pytest

from sitl.harness.experiment import Limits, Tracking


def _yaw_q(yaw_rad: float) -> tuple[float, float, float, float]:
    return (math.cos(yaw_rad / 2.0), 0.0, 0.0, math.sin(yaw_rad / 2.0))


def test_the_heading_error_is_wrapped_across_pi() -> None:
    # flying 179 deg against a reference of -179 deg is 2 deg off, not 358
    for yaw_deg, ref_deg, off_deg in ((179.0, -179.0, 2.0), (-30.0, 0.0, 30.0)):
        track = Tracking(0.0, Limits())
        p = (0.0, 0.0, 0.0)
        track.add(0.0, p, p, _yaw_q(math.radians(yaw_deg)), math.radians(ref_deg))
        rmse, mx = track.heading_deg()
        assert rmse == pytest.approx(off_deg, abs=1e-9) and mx == pytest.approx(off_deg, abs=1e-9)


def test_the_heading_rmse_and_maximum_count_only_the_metrics_window() -> None:
    track = Tracking(1.0, Limits())
    p = (0.0, 0.0, 0.0)
    # before the window: a 90 deg error that must not count
    track.add(0.5, p, p, _yaw_q(math.radians(90.0)), 0.0)
    for t, yaw_deg in ((1.0, 3.0), (1.1, -4.0), (1.2, 0.0)):
        track.add(t, p, p, _yaw_q(math.radians(yaw_deg)), 0.0)
    rmse, mx = track.heading_deg()
    assert rmse == pytest.approx(math.sqrt((9.0 + 16.0 + 0.0) / 3.0), rel=1e-9)
    assert mx == pytest.approx(4.0, rel=1e-9)


def test_without_a_sample_in_the_window_the_heading_figures_are_nan() -> None:
    track = Tracking(1.0, Limits())
    track.add(0.2, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), _yaw_q(0.3), 0.0)
    assert all(math.isnan(x) for x in track.heading_deg())
