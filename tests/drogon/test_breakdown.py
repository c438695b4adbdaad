"""Maneuver labels from the ground truth and the per-group tables of ``evaluate``."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from app.cli import main
from drogon.evaluate import BREAKDOWNS, const_vel_method, evaluate
from drogon.maneuvers import MANEUVERS, classify
from drogon.samples import write_npz_dataset

DT = 0.1


def _track(speed0: float, accel: float = 0.0, yaw_rate: float = 0.0, tau=10, delta=40):
    """Past and future of one agent starting along +x: ``(tau, 2)``, ``(delta, 2)``."""
    xy, heading, v = np.zeros(2), 0.0, speed0
    past = [xy.copy()]
    for _ in range(tau - 1):  # the past at constant speed and heading
        xy = xy + v * DT * np.array([np.cos(heading), np.sin(heading)])
        past.append(xy.copy())
    fut = []
    for _ in range(delta):
        v = max(0.0, v + accel * DT)
        heading += yaw_rate * DT if v > 0.1 else 0.0
        xy = xy + v * DT * np.array([np.cos(heading), np.sin(heading)])
        fut.append(xy.copy())
    return np.array(past), np.array(fut)


CASES = {
    "straight": dict(speed0=10.0),
    "left": dict(speed0=6.0, yaw_rate=np.pi / 2 / 3.0),
    "right": dict(speed0=6.0, yaw_rate=-np.pi / 2 / 3.0),
    "stationary": dict(speed0=0.0),
    "starting": dict(speed0=0.0, accel=2.0),
    "stopping": dict(speed0=8.0, accel=-4.0),
}


def test_every_maneuver_is_recognised_from_the_ground_truth():
    tracks = [_track(**kw) for kw in CASES.values()]
    past = np.stack([p for p, _ in tracks])
    fut = np.stack([f for _, f in tracks])
    labels = classify(past, np.ones(past.shape[:2], bool), fut, np.ones(fut.shape[:2], bool), DT)
    assert list(labels) == list(CASES)
    assert set(labels) <= set(MANEUVERS)


def test_maneuvers_are_unknown_without_data_and_rotation_invariant():
    past, fut = _track(**CASES["left"])
    pv, fv = np.ones((1, 10), bool), np.ones((1, 40), bool)
    assert classify(past[None], pv, fut[None], np.zeros_like(fv), DT)[0] == "unknown"
    one = np.zeros_like(pv)
    one[:, -1] = True  # no velocity at t0
    assert classify(past[None], one, fut[None], fv, DT)[0] == "unknown"
    c, s = np.cos(2.0), np.sin(2.0)
    rot = np.array([[c, -s], [s, c]])
    assert classify((past @ rot.T)[None], pv, (fut @ rot.T)[None], fv, DT)[0] == "left"


def test_evaluate_breaks_every_table_down_and_the_groups_add_up(scenes):
    res = evaluate([const_vel_method()], scenes, progress=False, agents="all")["Const-Vel"]
    assert set(res["by"]) == set(BREAKDOWNS)
    for kind in BREAKDOWNS:
        groups = res["by"][kind]
        for h in ("1.0", "4.0"):
            total = sum(g["num_agents"][h] for g in groups.values())
            assert total == res["num_agents"][h], (kind, h)
            mean = sum(g["fde_m"][h] * g["num_agents"][h] for g in groups.values() if g["fde_m"][h])
            assert mean / total == pytest.approx(res["fde_m"][h], rel=1e-9)


def test_empty_split_error_names_the_fix(tmp_path, scene_factory):
    data = write_npz_dataset(tmp_path / "one", [scene_factory(0)])  # one intersection
    r = CliRunner().invoke(
        main,
        ["evaluate", "--predictor", "const-vel", "--data", str(data), "--split", "test"],
    )
    assert r.exit_code != 0
    assert "--split all" in r.output and "1 intersection" in r.output


def test_evaluate_json_holds_the_breakdowns(tmp_path, scene_factory):
    torch.set_num_threads(1)
    data = write_npz_dataset(tmp_path / "d", [scene_factory(s) for s in range(2)])
    out = tmp_path / "e.json"
    r = CliRunner().invoke(
        main,
        [
            "evaluate",
            "--predictor",
            "const-vel",
            "--data",
            str(data),
            "--split",
            "all",
            "--json",
            str(out),
        ],
    )
    assert r.exit_code == 0, r.output
    assert "| By maneuver, 4.0 s |" in r.output
    res = json.loads(out.read_text())["Const-Vel"]
    assert set(res["by"]["maneuver"]) <= set(MANEUVERS)


def test_mixture_mean_is_the_weighted_mean_of_the_samples():
    from drogon.evaluate import mixture_mean
    from drogon.predictor import Prediction

    traj = np.zeros((2, 3, 4, 2), np.float32)
    traj[:, 0] = 1.0
    traj[:, 2] = 4.0
    w = np.array([[0.5, 0.25, 0.25], [0.0, 1.0, 0.0]], np.float32)
    m = mixture_mean(Prediction(traj, w, np.full((2, 5), 0.2), np.ones(2, bool)))
    assert m.trajectories_m.shape == (2, 1, 4, 2) and m.weights.shape == (2, 1)
    np.testing.assert_allclose(m.trajectories_m[0], 1.5)
    np.testing.assert_allclose(m.trajectories_m[1], 0.0)


def test_evaluate_every_takes_a_spread_subset(tmp_path, scene_factory):
    scenes = [scene_factory(s) for s in range(4)]
    data = write_npz_dataset(tmp_path / "d", scenes)
    counts = {}
    for every in (1, 2):
        out = tmp_path / f"e{every}.json"
        args = ["evaluate", "--predictor", "const-vel", "--data", str(data), "--split", "all"]
        r = CliRunner().invoke(main, [*args, "--every", str(every), "--json", str(out)])
        assert r.exit_code == 0, r.output
        counts[every] = json.loads(out.read_text())["Const-Vel"]["num_agents"]["1.0"]
    sub = evaluate([const_vel_method()], scenes[::2], progress=False)["Const-Vel"]
    assert counts[2] == sub["num_agents"]["1.0"] < counts[1]
