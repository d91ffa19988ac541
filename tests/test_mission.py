"""Missions: loading, validation and the references they give."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from companion.config import ConfigError
from companion.mission import MISSIONS_DIR, MissionPlan, load_mission


def test_helix_plan_phases_and_smooth_entry() -> None:
    plan = MissionPlan(load_mission(MISSIONS_DIR / "helix.toml"), (1.0, 2.0, 0.1), 10.0)
    assert plan.phase(10.5) == "takeoff" and plan.phase(14.5) == "hover" and plan.phase(16.0) == "helix"
    r = plan.reference(plan.t_helix)
    assert r.velocity_m_s == pytest.approx((0.0, 0.0, 0.0)) and r.acceleration_m_s2 == pytest.approx((0, 0, 0))
    assert plan.reference(plan.t_hover1).position_m == pytest.approx((1.0, 2.0, 1.6))


def test_waypoint_plan_reaches_each_point_at_rest() -> None:
    m = load_mission(MISSIONS_DIR / "square.toml")
    plan = MissionPlan(m, (0.0, 0.0, 0.0), 0.0)
    ends = [t0 + dur for t0, dur, _, _ in plan.segments]
    expect = [(1.0, 0.0, 1.5), (1.0, 0.0, 1.5), (1.0, 1.0, 1.5), (1.0, 1.0, 1.5), (0.0, 1.0, 2.0), (0.0, 1.0, 2.0),
              (0.0, 0.0, 1.5)]
    for t, p in zip(ends, expect, strict=True):
        r = plan.reference(t - 1e-9)
        assert r.position_m == pytest.approx(p, abs=1e-6)
        assert max(abs(v) for v in r.velocity_m_s) < 1e-4
    assert plan.phase(plan.t_end + 0.1) == "done"


def test_invalid_missions_name_file_and_key(tmp_path: Path) -> None:
    text = (MISSIONS_DIR / "square.toml").read_text()
    bad = tmp_path / "m.toml"
    bad.write_text(re.sub(r"speed_m_s = 0.5", "speed_m_s = -1", text, count=1))
    with pytest.raises(ConfigError) as err:
        load_mission(bad)
    assert err.value.key == "waypoint[0].speed_m_s" and str(bad) in str(err.value)
    bad.write_text((MISSIONS_DIR / "helix.toml").read_text().replace("ramp_s = 2.0", "ramp_s = 20.0"))
    with pytest.raises(ConfigError, match="ramp shorter than the helix"):
        load_mission(bad)
