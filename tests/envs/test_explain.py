"""``drogon-sim explain``: who held the prediction-aware planner back, decision by decision."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from envs.explain import decision_record, format_decision
from envs.planners import AgentRisks, PredictionAwarePlanner
from tests.envs.test_planners import _line, _obs, _with_pred


def _crossing_obs():
    # row 0: a car crossing the ego's lane 20 m ahead, right to left, at 8 m/s (it meets
    # the ego at about 2.5 s); row 1: a car far ahead in the next lane going the same way.
    obs = _obs(speed=8.0, agents=[(20.0, -20.0, 0.0, 8.0), (60.0, 3.5, 8.0, 0.0)])
    cross = np.stack([_line(20.0, -20.0, 0.0, 8.0)] * 2)
    ahead = np.stack([_line(60.0, 3.5, 8.0, 0.0)] * 2)
    return _with_pred(obs, {0: cross, 1: ahead})


def test_the_planner_names_the_agents_behind_a_risk():
    pl = PredictionAwarePlanner()
    assert pl.last_agent_risks.for_accel(1.0) == {} and pl.last_agent_risks.worst() == {}
    obs = _crossing_obs()
    pl.act(obs)
    risks = pl.last_agent_risks
    assert isinstance(risks, AgentRisks) and risks.p_agent.shape[0] == len(risks.accels_mps2)
    go = risks.for_accel(1.0)
    assert set(go) == {0} and go[0] == pytest.approx(1.0)  # both samples cross the ego
    assert pl.last_risks[1.0] == pytest.approx(1.0)
    assert 1 not in risks.worst()  # the car in the next lane never comes near
    assert risks.for_accel(0.123) == {}  # not a candidate
    # a candidate's risk is what its agents' hit weights make of it
    for a in risks.accels_mps2:
        p = np.array(list(risks.for_accel(float(a)).values()) or [0.0])
        assert pl.last_risks[float(a)] == pytest.approx(1.0 - np.prod(1.0 - p))
    # nothing near: an empty record, not the last one
    pl.act(_with_pred(_obs(speed=8.0), {}))
    assert pl.last_agent_risks.worst() == {}


def test_a_decision_record_says_who_held_the_ego_back():
    pl = PredictionAwarePlanner()
    obs = _crossing_obs()
    action = pl.act(obs)
    d = decision_record(1.5, obs, pl, action, ("crosser", "ahead"))
    assert d["cap_mps2"] == round(pl.accel_cap(obs), 3)  # the cap the decision used
    assert d["t_s"] == 1.5 and d["speed_mps"] == pytest.approx(8.0)
    assert d["wanted_mps2"] == max(a for a in pl.params.accels_mps2 if a <= d["cap_mps2"])
    assert d["held"] and d["accel_mps2"] < d["cap_mps2"]
    assert d["wanted_risk"] > pl.params.max_risk
    assert [a["id"] for a in d["agents"]] == ["crosser"]
    assert d["agents"][0]["speed_mps"] == pytest.approx(8.0) and not d["agents"][0]["stands"]
    assert d["agents"][0]["kind"] == "crossing"
    line = format_decision(d)
    assert "<- crosser p=" in line and "light  green" in line
    json.dumps(d)  # JSON-ready
    # a free road: not held
    free = _with_pred(_obs(speed=8.0), {})
    d2 = decision_record(0.0, free, pl, pl.act(free), ())
    assert not d2["held"] and d2["agents"] == []


def test_agent_kinds():
    from envs.explain import agent_kind

    assert agent_kind(1.0, 0.1, True) == "vulnerable"
    assert agent_kind(1.0, 0.1, False) == "standing"
    assert agent_kind(0.9, 5.0, False) == "same direction"
    assert agent_kind(-0.9, 5.0, False) == "oncoming"
    assert agent_kind(0.0, 5.0, False) == agent_kind(0.69, 5.0, False) == "crossing"


def test_explain_refuses_what_it_cannot_replay():
    from envs.explain import explain_episode
    from envs.suite import SuiteConfig, SuiteError

    cfg = SuiteConfig(planners=("idm",), predictors=("none",), scenarios=("x",))
    with pytest.raises(SuiteError, match="prediction planner with one predictor"):
        explain_episode(cfg, "x", 0)
    from envs.commands import explain

    r = CliRunner().invoke(explain, ["--episode", "0", "--planner-config", '{"idm": {}}'])
    assert r.exit_code == 2 and "prediction planner only" in r.output
    r = CliRunner().invoke(explain, ["--episode", "-1"])
    assert r.exit_code == 2


@pytest.mark.sumo
def test_explain_replays_the_suites_episode(scenario_dir, tmp_path):
    from envs.commands import explain
    from envs.suite import SuiteConfig, run_suite

    env = {"warmup_s": [4.0, 6.0], "time_limit_s": 6.0}
    cfg = SuiteConfig(
        planners=("prediction",), predictors=("const-vel",), scenarios=(scenario_dir,),
        episodes=2, seed=3, env=env, num_samples=2, horizon_steps=20,
    )  # fmt: skip
    suite = {r["episode"]: r for r in run_suite(cfg)["rows"]}
    out = tmp_path / "ex.json"
    args = [
        "--scenario", scenario_dir, "--episode", "1", "--seed", "3", "--samples", "2",
        "--horizon-steps", "20", "--env-config", json.dumps(env), "--all", "--json", str(out),
    ]  # fmt: skip
    r = CliRunner().invoke(explain, args)
    assert r.exit_code == 0, r.output
    doc = json.loads(out.read_text())
    row = doc["row"]
    for key in ("seed", "termination", "steps", "sim_s", "route_completion", "collision"):
        assert row[key] == suite[1][key], key
    assert len(doc["decisions"]) == row["steps"]
    assert [d["t_s"] for d in doc["decisions"][:3]] == [0.0, 0.1, 0.2]
    assert f"episode 1 (seed {suite[1]['seed']})" in r.output
    assert r.output.count("\nt ") + r.output.startswith("t ") == row["steps"]  # --all
    # the replay leaves nothing behind: a suite run after it gives the same rows
    strip = lambda rows: [{k: v for k, v in x.items() if k != "wall_s"} for x in rows]  # noqa: E731
    again = {x["episode"]: x for x in run_suite(cfg)["rows"]}
    assert strip([again[0], again[1]]) == strip([suite[0], suite[1]])


def test_a_process_keeps_one_predictor_per_set_of_options():
    pytest.importorskip("torch")
    from envs.suite import SuiteConfig, _predictor_for

    def cfg(**kw):
        return SuiteConfig(planners=("prediction",), predictors=("drogon",), scenarios=("x",),
                           predictor_kwargs={"drogon": kw} if kw else {})  # fmt: skip

    plain, snap = _predictor_for("drogon", cfg()), _predictor_for("drogon", cfg(standing="snap"))
    assert plain is _predictor_for("drogon", cfg())  # built once per process and options
    assert (plain.standing, snap.standing) == ("const-vel", "snap")  # not the one built first
