"""Closed-loop suites and the ``closed-loop`` command."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from envs.commands import closed_loop
from envs.suite import SuiteConfig, SuiteError, combos, episode_seed, markdown_table, run_suite


def test_config_checks_and_combos():
    with pytest.raises(SuiteError, match="unknown planner"):
        SuiteConfig(planners=("nope",), predictors=("none",), scenarios=("x",))
    with pytest.raises(SuiteError, match="unknown predictor"):
        SuiteConfig(planners=("idm",), predictors=("psychic",), scenarios=("x",))
    cfg = SuiteConfig(
        planners=("idm", "prediction"), predictors=("const-vel", "oracle"), scenarios=("x",)
    )
    assert combos(cfg) == [("idm", "none"), ("prediction", "const-vel"), ("prediction", "oracle")]
    assert episode_seed(0, "a", 1) == episode_seed(0, "a", 1) != episode_seed(0, "a", 2)


def test_cli_rejects_bad_input():
    r = CliRunner().invoke(closed_loop, ["--planner", "warp-drive"])
    assert r.exit_code == 2 and "unknown planner 'warp-drive'" in r.output
    r = CliRunner().invoke(closed_loop, ["--env-config", '{"time_limt_s": 3}'])
    assert r.exit_code == 2 and "time_limt_s" in r.output
    assert "--env-config: unknown config key(s)" in r.output and "'time_limit_s'" in r.output
    r = CliRunner().invoke(closed_loop, ["--env-config", "{oops"])
    assert r.exit_code == 2 and "not valid JSON" in r.output
    r = CliRunner().invoke(closed_loop, ["--frames", "rgb"])
    assert r.exit_code == 2 and "'rgb' is not one of 'lidar', 'analytic'" in r.output


def test_planner_config_reaches_the_planner_and_bad_keys_are_named():
    from envs.commands import _planner_kwargs
    from envs.planners import make_planner

    kw = _planner_kwargs('{"prediction": {"max_risk": 0.25, "headway_s": 1.5}}', "ppo.zip")
    assert kw == {"prediction": {"max_risk": 0.25, "headway_s": 1.5}, "policy": {"path": "ppo.zip"}}
    planner = make_planner("prediction", **kw["prediction"])
    assert planner.params.max_risk == 0.25 and planner.idm.params.headway_s == 1.5
    assert make_planner("prediction").params.max_risk != 0.25  # the defaults stay
    r = CliRunner().invoke(closed_loop, ["--planner-config", '{"prediction": {"max_rsk": 1}}'])
    assert r.exit_code == 2 and "['max_rsk']" in r.output and "'max_risk'" in r.output
    r = CliRunner().invoke(closed_loop, ["--planner-config", '{"idm": {"max_risk": 1}}'])
    assert r.exit_code == 2 and "of planner 'idm'" in r.output
    r = CliRunner().invoke(closed_loop, ["--planner-config", '{"ppo": {}}'])
    assert r.exit_code == 2 and "unknown planner 'ppo'" in r.output
    r = CliRunner().invoke(closed_loop, ["--planner-config", '{"idm": 3}'])
    assert r.exit_code == 2 and "JSON object of objects" in r.output


def _settings(planners, **prediction):
    from envs.planners import PLANNERS

    return {n: PLANNERS[n].settings(**(prediction if n == "prediction" else {})) for n in planners}


def _result(pairs, episodes=2, collision=0.0, **cfg):
    config = {
        "planner_settings": _settings({p for p, _ in pairs}),
        "planners": sorted({p for p, _ in pairs}),
        "predictors": sorted({q for _, q in pairs}),
        "scenarios": ["x"],
        "episodes": episodes,
        "seed": 0,
        "replan_hz": 2.0,
        "num_samples": 20,
        "horizon_steps": 40,
        "env": {},
        "egos": 1,
        **cfg,
    }
    rows = [
        {
            "planner": p,
            "predictor": q,
            "frames": "tracks",
            "scenario": "x",
            "episode": e,
            "collision": collision,
            "route_completion": 1.0,
        }
        for p, q in pairs
        for e in range(episodes)
    ]
    return {"config": config, "rows": rows, "wall_s": 1.0}


def test_merging_replaces_the_pairs_run_again_and_keeps_the_others():
    from envs.suite import merge_results

    old = _result([("idm", "none"), ("prediction", "const-vel"), ("prediction", "drogon")])
    new = _result([("prediction", "drogon")], collision=1.0)
    merged = merge_results(old, new)
    table = {(r["planner"], r["predictor"]): r for r in merged["table"]}
    assert set(table) == {("idm", "none"), ("prediction", "const-vel"), ("prediction", "drogon")}
    assert table[("prediction", "drogon")]["collision"] == 1.0  # the new rows
    assert table[("prediction", "const-vel")]["collision"] == 0.0  # the old ones kept
    assert len(merged["rows"]) == 6 and merged["wall_s"] == 2.0
    assert merged["merged"][0]["pairs"] == [["prediction", "drogon"]]
    with pytest.raises(SuiteError, match=r"episodes: 2 -> 3"):
        merge_results(old, _result([("prediction", "drogon")], episodes=3))
    # the planner's settings must match too: the new pairs drove with another margin
    other = _result([("prediction", "drogon")])
    other["config"]["planner_settings"] = _settings(["prediction"], safety_margin_m=0.7)
    with pytest.raises(
        SuiteError, match=r"planner_settings\[prediction\]\[safety_margin_m\]: 0.5 -> 0.7"
    ):
        merge_results(old, other)
    # a setting older results lack (run before it existed) is at its default: it merges
    # if the new run drove with the default, and is named if not
    older = _result([("prediction", "const-vel"), ("prediction", "drogon")])
    del older["config"]["planner_settings"]["prediction"]["emergency_within_s"]
    assert len(merge_results(older, new)["rows"]) == 4
    changed = _result([("prediction", "drogon")])
    changed["config"]["planner_settings"] = _settings(["prediction"], emergency_within_s=2.0)
    with pytest.raises(SuiteError, match=r"\[emergency_within_s\]: None -> 2.0"):
        merge_results(older, changed)
    # a setting recorded only once it existed, whose default changed since, is read at
    # the value the planner drove with before: results that lack it do not merge with
    # a run at today's default
    del older["config"]["planner_settings"]["prediction"]["touch_tiebreak_inside"]
    assert _settings(["prediction"])["prediction"]["touch_tiebreak_inside"] is True
    with pytest.raises(SuiteError, match=r"\[touch_tiebreak_inside\]: None -> True"):
        merge_results(older, new)
    before = _result([("prediction", "drogon")])
    before["config"]["planner_settings"] = _settings(["prediction"], touch_tiebreak_inside=False)
    assert len(merge_results(older, before)["rows"]) == 4
    # results that do not say what their planner drove with cannot be merged with it
    del old["config"]["planner_settings"]
    with pytest.raises(SuiteError, match="planner_settings"):
        merge_results(old, new)


def test_a_result_read_back_from_json_merges_with_a_fresh_one():
    from envs.suite import merge_results

    # a fresh result holds tuples (scenarios, the planner's accelerations), its file lists
    stored = json.loads(
        json.dumps(_result([("prediction", "const-vel"), ("prediction", "drogon")]))
    )
    assert isinstance(stored["config"]["planner_settings"]["prediction"]["accels_mps2"], list)
    fresh = _result([("prediction", "drogon")], collision=1.0, scenarios=("x",))
    assert isinstance(fresh["config"]["planner_settings"]["prediction"]["accels_mps2"], tuple)
    merged = merge_results(stored, fresh)
    assert {r["predictor"]: r["collision"] for r in merged["table"]} == {
        "const-vel": 0.0,
        "drogon": 1.0,
    }
    json.dumps(merged)


def test_suite_results_record_the_resolved_planner_settings():
    from envs.suite import SuiteConfig, planner_settings

    cfg = SuiteConfig(
        planners=("idm", "prediction"),
        predictors=("none",),
        scenarios=("x",),
        planner_kwargs={"prediction": {"safety_margin_m": 0.7}},
    )
    got = planner_settings(cfg)
    assert got["prediction"]["safety_margin_m"] == 0.7
    assert got["prediction"]["body"] == "boxes" and "headway_s" in got["prediction"]["idm"]
    assert got["idm"]["headway_s"] == got["prediction"]["idm"]["headway_s"]


def test_suite_results_record_the_resolved_predictor_settings():
    from envs.drogon_adapter import LOOP_LATENT_SCALE
    from envs.suite import SuiteConfig, merge_results, predictor_settings

    cfg = SuiteConfig(
        planners=("prediction",),
        predictors=("const-vel", "drogon", "none"),
        scenarios=("x",),
        predictor_kwargs={"drogon": {"standing": "snap"}},
    )
    got = predictor_settings(cfg)
    assert got["const-vel"] == {"history_frames": 5} and got["none"] == {}
    d = got["drogon"]  # the adapter's defaults, the suite's options on top, no model read
    assert d["standing"] == "snap" and d["latent_scale"] == LOOP_LATENT_SCALE
    assert d["checkpoint"] == "checkpoints/drogon-small"  # relative to the repository
    json.dumps(got)  # plain JSON values
    # merged pairs bring their settings; the others keep theirs
    old = _result([("prediction", "const-vel"), ("prediction", "drogon")])
    new = _result([("prediction", "drogon")], predictor_settings={"drogon": {"latent_scale": 0.5}})
    assert merge_results(old, new)["config"]["predictor_settings"] == {
        "drogon": {"latent_scale": 0.5}
    }
    old["config"]["predictor_settings"] = {"const-vel": {"history_frames": 5}, "drogon": d}
    merged = merge_results(old, new)["config"]["predictor_settings"]
    assert merged == {"const-vel": {"history_frames": 5}, "drogon": {"latent_scale": 0.5}}


def test_drogon_settings_tell_two_checkpoints_at_one_path_apart(tmp_path):
    from envs.predictors import predictor_settings

    run = tmp_path / "run"
    run.mkdir()
    (run / "model.safetensors").write_bytes(b"weights one")
    first = predictor_settings("drogon", checkpoint=run)
    assert first["checkpoint"] == str(run) and len(first["checkpoint_sha256"]) == 16
    file_form = predictor_settings("drogon", checkpoint=run / "model.safetensors")
    assert file_form["checkpoint_sha256"] == first["checkpoint_sha256"]  # folder or file
    (run / "model.safetensors").write_bytes(b"weights two")  # refreshed in place
    assert (
        predictor_settings("drogon", checkpoint=run)["checkpoint_sha256"]
        != first["checkpoint_sha256"]
    )
    assert predictor_settings("drogon", checkpoint=tmp_path / "none")["checkpoint_sha256"] is None


def test_update_refuses_a_mismatch_and_leaves_the_file(tmp_path, monkeypatch):
    import envs.suite as suite

    path = tmp_path / "suite.json"
    path.write_text(json.dumps(_result([("idm", "none")], episodes=5)))
    before = path.read_text()
    monkeypatch.setattr(
        suite, "run_suite", lambda cfg, **kw: _result([("idm", "none")], episodes=1)
    )
    args = ["--planner", "idm", "--predictor", "none", "--scenarios", "x", "--episodes", "1"]
    r = CliRunner().invoke(closed_loop, [*args, "--json", str(path), "--update"])
    assert r.exit_code == 1 and "episodes: 5 -> 1" in r.output and "left as it was" in r.output
    assert path.read_text() == before
    kept = tmp_path / "suite.not-merged.json"  # the run's own results are not lost
    assert str(kept) in r.output.replace("\n", "")
    assert json.loads(kept.read_text())["config"]["episodes"] == 1
    r = CliRunner().invoke(closed_loop, [*args, "--update"])
    assert r.exit_code == 2 and "--update needs --json FILE" in r.output


def test_frames_and_checkpoint_reach_the_drogon_predictor():
    from envs.commands import _drogon_kwargs

    assert _drogon_kwargs(None, None) == {}
    assert _drogon_kwargs(None, "analytic") == {"drogon": {"bev": "analytic"}}
    assert _drogon_kwargs("ck", "lidar") == {"drogon": {"checkpoint": "ck", "bev": "lidar"}}


@pytest.mark.sumo
def test_suite_runs_and_is_reproducible(scenario_dir, tmp_path):
    cfg = SuiteConfig(
        planners=("idm", "prediction"),
        predictors=("const-vel",),
        scenarios=(scenario_dir,),
        episodes=2,
        seed=5,
        env={"warmup_s": (4.0, 6.0), "time_limit_s": 4.0},
        horizon_steps=20,
        num_samples=2,
    )
    a = run_suite(cfg)
    b = run_suite(cfg)
    assert len(a["rows"]) == 4
    strip = lambda rows: [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]  # noqa: E731
    assert strip(a["rows"]) == strip(b["rows"])
    table = markdown_table(a["table"])
    assert table.count("\n") == 3 and "| idm | none | - | 2 |" in table
    # the table says what each predictor read of the env
    assert {r["predictor"]: r["frames"] for r in a["table"]} == {"none": "-", "const-vel": "tracks"}
    # Paired: both planners see the same episode seeds.
    seeds = {(r["planner"], r["episode"]): r["seed"] for r in a["rows"]}
    assert seeds[("idm", 0)] == seeds[("prediction", 0)]


@pytest.mark.sumo
@pytest.mark.slow
def test_cli_local_workers_match_one_process(scenario_dir, tmp_path):
    args = [
        "--planner",
        "idm",
        "--predictor",
        "none",
        "--scenarios",
        scenario_dir,
        "--episodes",
        "3",
        "--env-config",
        '{"warmup_s": [4, 6], "time_limit_s": 4}',
    ]
    r1 = CliRunner().invoke(closed_loop, args + ["--json", str(tmp_path / "a.json")])
    r2 = CliRunner().invoke(
        closed_loop,
        args
        + ["--workers", "2", "--json", str(tmp_path / "b.json"), "--video", str(tmp_path / "vid")]
        + ["--plot", str(tmp_path / "suite.png")],
    )
    assert r1.exit_code == 0, r1.output
    assert r2.exit_code == 0, r2.output
    rows = [json.loads((tmp_path / n).read_text())["rows"] for n in ("a.json", "b.json")]
    drop = ("wall_s", "video")
    assert [{k: v for k, v in r.items() if k not in drop} for r in rows[0]] == [
        {k: v for k, v in r.items() if k not in drop} for r in rows[1]
    ]
    assert list((tmp_path / "vid").iterdir())
    assert (tmp_path / "suite.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.sumo
def test_sumo_failures_end_their_episode_and_the_suite_goes_on(scenario_dir, monkeypatch):
    from sim.runner import SumoError, SumoSimulation

    real_start, real_step = SumoSimulation.start, SumoSimulation.step
    calls = {"start": 0, "step": 0}

    def start(self):
        calls["start"] += 1
        if calls["start"] == 1:
            raise SumoError("SUMO failed to start: injected")
        return real_start(self)

    def start_counting(self):
        calls["step"] = 0
        return start(self)

    def step(self):
        calls["step"] += 1
        if calls["start"] == 2 and calls["step"] == 30:  # the second episode, after warm-up
            raise SumoError("SUMO step failed: injected")
        return real_step(self)

    monkeypatch.setattr(SumoSimulation, "start", start_counting)
    monkeypatch.setattr(SumoSimulation, "step", step)
    cfg = SuiteConfig(
        planners=("idm",),
        predictors=("none",),
        scenarios=(scenario_dir,),
        episodes=3,
        env={"warmup_s": (4.0, 6.0), "time_limit_s": 4.0},
    )
    out = run_suite(cfg)
    terms = [r["termination"] for r in out["rows"]]
    assert terms[0] == "reset_error" and "injected" in out["rows"][0]["error"]
    assert terms[1] == "sumo_error" and "injected" in out["rows"][1]["error"]
    assert terms[2] not in ("reset_error", "sumo_error")
    assert out["rows"][0]["collision"] is None and out["table"][0]["failed_episodes"] == 2.0
    assert "driving score" in markdown_table(out["table"])


def test_predictor_config_reaches_the_predictor_and_bad_keys_are_named():
    from envs.commands import _predictor_kwargs

    assert _predictor_kwargs(None, None, None) == {}
    kw = _predictor_kwargs('{"drogon": {"standing": "snap"}}', None, "analytic")
    assert kw == {"drogon": {"standing": "snap", "bev": "analytic"}}
    r = CliRunner().invoke(closed_loop, ["--predictor-config", '{"drogon": {"standin": 1}}'])
    assert r.exit_code == 2 and "drogon" in r.output and "'standin'" in r.output
    r = CliRunner().invoke(closed_loop, ["--predictor-config", '{"drogon": {"standing": "x"}}'])
    assert r.exit_code == 2 and "unknown standing 'x'" in r.output
    r = CliRunner().invoke(closed_loop, ["--predictor-config", '{"psychic": {}}'])
    assert r.exit_code == 2 and "unknown predictor 'psychic'" in r.output
    r = CliRunner().invoke(closed_loop, ["--predictor-config", '["drogon"]'])
    assert r.exit_code == 2 and "JSON object of objects" in r.output
