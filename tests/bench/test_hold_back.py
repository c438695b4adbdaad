"""``bench/hold_back.py``: held-back seconds by agent kind, per episode and per predictor."""

from __future__ import annotations

import json

import pytest

from tests.conftest import load_bench_script


@pytest.fixture(scope="module")
def hb():
    return load_bench_script("hold_back")


def _decision(held, kind=None):
    return {"held": held, "agents": [{"kind": kind}] if kind else []}


def test_an_episode_charges_each_held_decision_to_its_worst_agent(hb):
    out = {
        "row": {"termination": "time_limit", "collision": 0.0, "sim_s": 40.0},
        "decisions": [
            _decision(True, "standing"),
            _decision(True, "standing"),
            _decision(True, "crossing"),
            _decision(False, "oncoming"),  # not held: not charged
            _decision(True),  # held with nobody named (cannot happen; not charged)
        ],
    }
    ep = hb.summarize_episode(out)
    assert ep["held_s"] == 0.4 and not ep["arrived"] and ep["termination"] == "time_limit"
    assert ep["held_s_by_kind"]["standing"] == 0.2 and ep["held_s_by_kind"]["crossing"] == 0.1
    assert ep["held_s_by_kind"]["oncoming"] == 0.0


def test_the_summary_pairs_the_episodes_of_the_predictors(hb):
    kinds = ("vulnerable", "standing", "same direction", "crossing", "oncoming")

    def ep(arrived, held, standing=0.0):
        by = dict.fromkeys(kinds, 0.0) | {"standing": standing}
        term = "arrived" if arrived else "time_limit"
        return {"termination": term, "arrived": arrived, "held_s": held, "held_s_by_kind": by}

    episodes = {
        "const-vel": {"a/0": ep(True, 1.0), "a/1": ep(False, 2.0), "a/2": ep(True, 0.0)},
        "drogon": {"a/0": ep(False, 9.0, 6.0), "a/1": ep(False, 3.0), "a/2": ep(True, 0.0)},
    }
    s = hb.summarize(episodes)
    assert s["const-vel"]["arrived"] == 2 and s["drogon"]["arrived"] == 1
    assert s["drogon"]["held_s_per_episode"] == 4.0
    assert s["drogon"]["held_s_per_episode_by_kind"]["standing"] == 2.0
    # a/1 times out for both: not a loss of either; a/0 is drogon's only loss
    assert s["drogon"]["timed_out_where_another_arrived"] == 1
    assert s["drogon"]["held_s_in_those"] == 9.0
    assert s["drogon"]["held_s_in_those_by_kind"]["standing"] == 6.0
    assert s["const-vel"]["timed_out_where_another_arrived"] == 0
    # only the episodes every predictor has are compared
    episodes["drogon"].pop("a/2")
    assert hb.summarize(episodes)["const-vel"]["episodes"] == 2


def test_bad_arguments_are_refused(hb, tmp_path):
    with pytest.raises(SystemExit):
        hb.main(["--predictors", "psychic", "--json", str(tmp_path / "x.json")])
    with pytest.raises(SystemExit):
        hb.main(["--episodes", "0", "--json", str(tmp_path / "x.json")])
    other = tmp_path / "other.json"
    other.write_text('{"setup": {"seed": 9}, "episodes": {}}')
    with pytest.raises(SystemExit):
        hb.main(["--json", str(other)])


def test_predictor_options_are_checked_and_recorded(hb, tmp_path, capsys):
    out = tmp_path / "x.json"
    with pytest.raises(SystemExit):
        hb.main(["--predictor-config", "{nope", "--json", str(out)])
    assert "not valid JSON" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        hb.main(["--predictors", "const-vel", "--predictor-config",
                 '{"drogon": {"standing": "model"}}', "--json", str(out)])  # fmt: skip
    assert "which --predictors does not run" in capsys.readouterr().err
    # a JSON made with other options is not resumed
    out.write_text('{"setup": {"seed": 0, "samples": 20, "time_limit_s": 40.0, "replan_hz": 2.0,'
                   ' "horizon_steps": 40}, "episodes": {}}')  # fmt: skip
    with pytest.raises(SystemExit):
        hb.main(["--predictor-config", '{"drogon": {"standing": "model"}}', "--json", str(out)])
    assert "another setup" in capsys.readouterr().err


def test_a_resume_after_a_changed_default_is_refused(hb, tmp_path, capsys):
    from envs.explain import AGENT_KINDS
    from envs.predictors import predictor_settings

    setup = {"seed": 0, "samples": 20, "time_limit_s": 40.0, "replan_hz": 2.0, "horizon_steps": 40}
    settings = {p: predictor_settings(p) for p in ("const-vel", "drogon")}
    done = {"termination": "arrived", "arrived": True, "collision": False, "sim_s": 9.0,
            "held_s": 0.0, "held_s_by_kind": dict.fromkeys(AGENT_KINDS, 0.0)}  # fmt: skip
    episodes = {p: {"urban-4way-signal/0": done} for p in settings}
    args = ["--scenarios", "urban-4way-signal", "--episodes", "1", "--workers", "1"]
    out = tmp_path / "x.json"
    # today's settings: every episode is in the file, so it resumes with nothing to replay
    out.write_text(json.dumps({"setup": {**setup, "predictor_settings": settings},
                               "episodes": episodes}))  # fmt: skip
    assert hb.main([*args, "--json", str(out)]) == 0
    # the same options, but DROGON's default was another then: refused
    settings["drogon"]["latent_scale"] += 1.0
    out.write_text(json.dumps({"setup": {**setup, "predictor_settings": settings},
                               "episodes": episodes}))  # fmt: skip
    with pytest.raises(SystemExit):
        hb.main([*args, "--json", str(out)])
    assert "another setup" in capsys.readouterr().err
