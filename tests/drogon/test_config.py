from __future__ import annotations

import dataclasses
import json

import pytest

from drogon.config import (
    CONFIGS,
    FIELD_SECTION,
    LEGACY_DEFAULTS,
    SECTIONS,
    VARIANTS,
    DrogonConfig,
    ModelConfig,
    make_config,
    parse_overrides,
)


def test_variants_apply_their_flags():
    assert make_config("small", "wo-intention").model.use_intention is False
    assert make_config("small", "wo-map").model.use_map is False
    assert make_config("small", "wo-penalty").loss.use_penalty is False
    e = make_config("small", "drogon-e").model
    assert e.goal_grid and e.num_goals == 25 and e.variant == "drogon-e"
    base = make_config("small", "drogon")
    assert (base.model.use_intention, base.model.use_map, base.loss.use_penalty) == (
        True,
        True,
        True,
    )
    assert base.model.goal_grid is False
    assert set(VARIANTS) == {"drogon", "wo-intention", "wo-map", "wo-penalty", "drogon-e"}


def test_paper_loss_weights_and_sizes():
    for cfg in CONFIGS.values():
        assert (cfg.loss.zeta, cfg.loss.eta, cfg.loss.mu) == (1.0, 0.1, 0.01)
        assert cfg.model.node_grid**2 == 25
    small = CONFIGS["small"].model
    assert (small.out_size_px, small.delta_out, small.out_res_m) == (40, 8, 2.0)
    assert CONFIGS["paper"].model.delta_out == 40
    assert CONFIGS["paper"].train.lr == 1e-3 and CONFIGS["paper"].run.max_steps == 40000


def test_every_field_has_one_section():
    names = [f.name for cls in SECTIONS.values() for f in dataclasses.fields(cls)]
    assert len(names) == len(set(names)) == len(FIELD_SECTION)
    assert FIELD_SECTION["d"] == "model" and FIELD_SECTION["zeta"] == "loss"
    assert FIELD_SECTION["lr"] == "train" and FIELD_SECTION["split_seed"] == "data"
    assert FIELD_SECTION["max_steps"] == "run"


def test_replace_routes_flat_names_to_their_sections():
    cfg = CONFIGS["small"].replace(lr=5e-4, d=24, max_steps=7, exclude_controls=("priority",))
    assert (cfg.train.lr, cfg.model.d, cfg.run.max_steps) == (5e-4, 24, 7)
    assert cfg.data.exclude_controls == ("priority",)
    assert cfg.loss == CONFIGS["small"].loss  # untouched sections are the same objects' values
    assert cfg.flat()["d"] == 24 and set(cfg.flat()) == set(FIELD_SECTION)
    with pytest.raises(ValueError, match=r"unknown DrogonConfig keys \['dd'\]"):
        CONFIGS["small"].replace(dd=3)


def test_round_trip_and_unknown_keys():
    cfg = make_config("paper", "drogon-e", {"lr": 5e-4})
    assert DrogonConfig.from_json(cfg.to_json()) == cfg
    assert set(cfg.to_dict()) == set(SECTIONS)
    assert DrogonConfig.from_dict(cfg.flat()) == cfg  # the flat form of older versions
    with pytest.raises(ValueError, match="unknown DrogonConfig keys \\['bogus'\\]"):
        DrogonConfig.from_dict({**cfg.flat(), "bogus": 1})
    with pytest.raises(ValueError, match=r"^run/config.json: unknown DrogonConfig keys \['lrr'\]"):
        DrogonConfig.from_dict({"lrr": 1}, where="run/config.json")
    with pytest.raises(ValueError, match=r"unknown DrogonConfig sections \['optim'\]"):
        DrogonConfig.from_dict({**cfg.to_dict(), "optim": {}})
    with pytest.raises(ValueError, match=r"^train: unknown TrainConfig keys \['d'\]"):
        DrogonConfig.from_dict({"train": {"d": 3}})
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
    small = CONFIGS["small"]
    with pytest.raises(ValueError, match="out_step"):
        small.replace(out_step=7)
    with pytest.raises(ValueError, match="out_size_px"):
        dataclasses.replace(small.model, out_size_px=30)
    with pytest.raises(ValueError, match="num_goals"):
        small.replace(goal_grid=True)
    with pytest.raises(ValueError, match="unknown lr_schedule 'linear'"):
        small.replace(lr_schedule="linear")
    with pytest.raises(ValueError, match="split_fractions must be 3 numbers summing to 1"):
        small.replace(split_fractions=(0.5, 0.1, 0.1))
    with pytest.raises(TypeError, match="DrogonConfig.model must be a ModelConfig"):
        DrogonConfig(model=small.loss)  # type: ignore[arg-type]


def test_stored_configs_without_newer_fields_rebuild_the_old_model():
    data = make_config("small").flat()  # an earlier version stored the whole run, flat
    for key in LEGACY_DEFAULTS:
        data.pop(key)
    old = DrogonConfig.from_stored(json.dumps(data))
    assert old.model.kinematic_context is False and old.model.anchor_head is False
    assert ModelConfig.from_stored(json.dumps(data)) == old.model  # other sections dropped
    new = make_config("small", overrides={"kinematic_context": True, "conv3d_time_stride": 2})
    assert DrogonConfig.from_stored(new.to_json()) == new
    assert ModelConfig.from_stored(new.model.to_json()) == new.model
    with pytest.raises(ValueError, match=r"unknown ModelConfig keys \['future_field'\]"):
        ModelConfig.from_stored(json.dumps({**new.model.to_dict(), "future_field": 1}))
