from __future__ import annotations

import dataclasses

import pytest

from drogon.config import CONFIGS, VARIANTS, DrogonConfig, make_config, parse_overrides


def test_variants_apply_their_flags():
    assert make_config("small", "wo-intention").use_intention is False
    assert make_config("small", "wo-map").use_map is False
    assert make_config("small", "wo-penalty").use_penalty is False
    e = make_config("small", "drogon-e")
    assert e.goal_grid and e.num_goals == 25
    base = make_config("small", "drogon")
    assert (base.use_intention, base.use_map, base.use_penalty, base.goal_grid) == (
        True,
        True,
        True,
        False,
    )
    assert set(VARIANTS) == {"drogon", "wo-intention", "wo-map", "wo-penalty", "drogon-e"}


def test_paper_loss_weights_and_sizes():
    for cfg in CONFIGS.values():
        assert (cfg.zeta, cfg.eta, cfg.mu) == (1.0, 0.1, 0.01)
        assert cfg.node_grid**2 == 25
    small = CONFIGS["small"]
    assert (small.out_size_px, small.delta_out, small.out_res_m) == (40, 8, 2.0)
    assert CONFIGS["paper"].delta_out == 40


def test_round_trip_and_unknown_keys():
    cfg = make_config("paper", "drogon-e", {"lr": 5e-4})
    assert DrogonConfig.from_json(cfg.to_json()) == cfg
    with pytest.raises(ValueError, match="unknown DrogonConfig keys \\['bogus'\\]"):
        DrogonConfig.from_dict({**cfg.to_dict(), "bogus": 1})
    with pytest.raises(ValueError, match=r"^run/config.json: unknown DrogonConfig keys \['lrr'\]"):
        DrogonConfig.from_dict({"lrr": 1}, where="run/config.json")
    with pytest.raises(ValueError, match="unknown config 'huge'"):
        make_config("huge")
    with pytest.raises(ValueError, match="unknown variant"):
        make_config("small", "w/o-map")


def test_parse_overrides():
    assert parse_overrides(["lr=0.01", "use_map=false", "name=x"]) == {
        "lr": 0.01,
        "use_map": False,
        "name": "x",
    }
    with pytest.raises(
        ValueError,
        match=r"^--set: unknown config key\(s\) \['lrr'\] \(did you mean 'lr'\?\); known: \[",
    ):
        parse_overrides(["lrr=1"])
    with pytest.raises(ValueError, match="key=value"):
        parse_overrides(["lr"])


def test_invalid_layouts_are_named():
    with pytest.raises(ValueError, match="out_step"):
        dataclasses.replace(CONFIGS["small"], out_step=7)
    with pytest.raises(ValueError, match="out_size_px"):
        dataclasses.replace(CONFIGS["small"], out_size_px=30)
    with pytest.raises(ValueError, match="num_goals"):
        dataclasses.replace(CONFIGS["small"], goal_grid=True)


def test_stored_configs_without_newer_fields_rebuild_the_old_model():
    import json

    from drogon.config import LEGACY_DEFAULTS

    data = make_config("small").to_dict()
    for key in LEGACY_DEFAULTS:
        data.pop(key)
    old = DrogonConfig.from_stored(json.dumps(data))
    assert old.kinematic_context is False
    new = make_config("small", overrides={"kinematic_context": True, "conv3d_time_stride": 2})
    assert DrogonConfig.from_stored(new.to_json()) == new
