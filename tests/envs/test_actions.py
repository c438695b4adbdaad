"""Action types: clips, errors."""

from __future__ import annotations

import numpy as np
import pytest

from envs.actions import ActionError, make_action_type
from envs.config import ConfigError, IntersectionConfig


def test_acceleration_clips_and_rejects():
    a = make_action_type("acceleration", IntersectionConfig())
    assert a.command(np.array([1.5], np.float32), 5.0).accel_mps2 == pytest.approx(1.5)
    c = a.command([100.0], 5.0)
    assert c.accel_mps2 == 3.0 and c.clipped
    assert a.command(-100.0, 5.0).accel_mps2 == -8.0
    with pytest.raises(ActionError, match="not finite"):
        a.command([float("nan")], 5.0)
    with pytest.raises(ActionError, match=r"shape \(2,\)"):
        a.command([1.0, 2.0], 5.0)
    with pytest.raises(ActionError, match="not numeric"):
        a.command("fast", 5.0)


def test_target_speed():
    a = make_action_type("target_speed", IntersectionConfig())
    c = a.command(2, 5.0)
    assert c.target_speed_mps == 9.0 and c.accel_mps2 == pytest.approx(3.0)  # 1.5 * 4 clipped to 3
    assert a.command(np.int64(0), 1.0).accel_mps2 == pytest.approx(-1.5)
    assert a.command(1.0, 4.5).accel_mps2 == 0.0
    for bad in (3, -1, 1.5, float("nan"), [0, 1]):
        with pytest.raises(ActionError):
            a.command(bad, 0.0)


def test_steering_clip_and_unknown():
    a = make_action_type("acceleration_steering", IntersectionConfig())
    c = a.command([0.0, 2.0], 5.0)
    assert c.steer_rad == 0.5 and c.clipped
    with pytest.raises(KeyError, match="known"):
        make_action_type("fly", IntersectionConfig())


def test_config_rejects_unknown_and_bad():
    with pytest.raises(ConfigError, match="unknown config key"):
        IntersectionConfig.from_dict({"max_agent": 3})
    with pytest.raises(ConfigError, match="max_agents"):
        IntersectionConfig(max_agents=0)
    with pytest.raises(ConfigError, match="accel_range_mps2"):
        IntersectionConfig(accel_range_mps2=(1.0, 2.0))
    cfg = IntersectionConfig.from_dict({"observation": "kinematics+bev", "warmup_s": [1, 2]})
    assert cfg.observation == ("kinematics", "bev") and cfg.warmup_s == (1, 2)
