from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from drogon.data.errors import DataFormatError, DataNotFoundError
from drogon.data.ethucy import (
    EthUcyConfig,
    EthUcyScenes,
    ethucy_split_files,
    load_ethucy,
    parse_ethucy_text,
    protocol_windows,
    read_ethucy_file,
)
from drogon.data.goals import grid_goal_centres, grid_goal_from_displacement, grid_goal_label
from drogon.data.protocol import (
    average_row,
    const_vel_predict,
    const_vel_xy,
    evaluate_ethucy,
    evaluate_samples,
    min_ade_fde,
    trajectory_only,
)
from sim.conventions import AgentClass, BevGrid

REAL = Path(__file__).resolve().parents[4] / "shared" / "data" / "ethucy" / "datasets"


def _write(path: Path, rows: list[tuple[float, float, float, float]], sep: str = "\t") -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(sep.join(str(v) for v in r) for r in rows) + "\n")
    return path


def _linear_rows(ped: int, frames: range, x0: float, y0: float, vx: float, vy: float) -> list:
    return [
        (f, ped, x0 + vx * (f - frames[0]) / 10, y0 + vy * (f - frames[0]) / 10) for f in frames
    ]


# -- parsing -------------------------------------------------------------------------------------


def test_parse_tolerates_tabs_spaces_blank_lines_comments_and_float_ids() -> None:
    text = "# header comment\n780.0\t1.0\t8.46\t3.59\n\n  790  1   9.57 3.79 \n\t\n800.0 2.0 -1.5e1 0\n"
    rows = parse_ethucy_text(text, "x.txt")
    assert rows.shape == (3, 5)
    np.testing.assert_array_equal(rows[:, 0], [780, 790, 800])
    np.testing.assert_array_equal(rows[:, 1], [1, 1, 2])
    np.testing.assert_array_equal(rows[:, 2:4], [[8.46, 3.59], [9.57, 3.79], [-15.0, 0.0]])
    np.testing.assert_array_equal(rows[:, 4], [2, 4, 6])  # 1-based line numbers


@pytest.mark.parametrize(
    ("text", "line", "needle"),
    [
        ("0 1 2 3\n10 1 2\n", 2, "expected 4"),
        ("0 1 2 3\n10 1 2 3 4\n", 2, "got 5"),
        ("0 1 2 3\n\n10 a 2 3\n", 3, "non-numeric"),
        ("0 1 nan 3\n", 1, "non-finite"),
        ("0.5 1 2 3\n", 1, "frame_id must be an integer"),
        ("0 1.25 2 3\n", 1, "ped_id must be an integer"),
        ("0 1 2 3\n0 1 2.5 3\n", 2, "appears twice in frame 0 (first at line 1)"),
    ],
)
def test_malformed_lines_name_file_and_line(text: str, line: int, needle: str) -> None:
    with pytest.raises(DataFormatError) as err:
        parse_ethucy_text(text, "bad.txt")
    assert f"bad.txt:{line}:" in str(err.value)
    assert needle in str(err.value)
    assert err.value.line == line


def test_read_infers_step_and_rejects_off_grid_frames(tmp_path: Path) -> None:
    p = _write(tmp_path / "a.txt", [(0, 1, 0, 0), (10, 1, 1, 0), (20, 1, 2, 0), (45, 2, 0, 0)])
    with pytest.raises(
        DataFormatError, match=r"a.txt:4: frame_id 45 is not on the grid 0 \+ k\*10"
    ):
        read_ethucy_file(p)
    t = read_ethucy_file(p, frame_step=5)
    assert t.frame_step == 5 and t.num_frames == 10
    empty = tmp_path / "empty.txt"
    empty.write_text("\n# nothing\n")
    with pytest.raises(DataFormatError, match="no observations"):
        read_ethucy_file(empty)
    with pytest.raises(DataNotFoundError):
        read_ethucy_file(tmp_path / "missing.txt")


def test_read_dense_tracks(tmp_path: Path) -> None:
    p = _write(tmp_path / "a.txt", [(100, 7, 1, 2), (110, 7, 3, 4), (130, 3, 5, 6)], sep=" ")
    t = read_ethucy_file(p)
    assert (t.frame0, t.frame_step, t.num_frames) == (100, 10, 4)
    np.testing.assert_array_equal(t.ped_ids, [3, 7])
    np.testing.assert_array_equal(t.frame_present, [True, True, False, True])
    np.testing.assert_array_equal(
        t.valid, [[False, False, False, True], [True, True, False, False]]
    )
    np.testing.assert_array_equal(t.xy_m[1, 1], [3, 4])
    assert t.frame_id(3) == 130


# -- protocol windows ----------------------------------------------------------------------------


def _fixture_file(tmp_path: Path) -> Path:
    rows = _linear_rows(1, range(0, 250, 10), 0.0, 0.0, 1.0, 0.0)  # 25 frames, all present
    rows += _linear_rows(2, range(0, 200, 10), 5.0, 5.0, 0.0, -0.5)  # frames 0..190
    rows += [r for r in _linear_rows(3, range(0, 250, 10), -3.0, 0.0, 0.0, 0.0) if r[0] != 120]
    rows += [(30, 9, 2.0, 2.0)]  # a bystander seen once
    return _write(tmp_path / "scene" / "test" / "f.txt", sorted(rows))


def test_windows_need_20_consecutive_frames_and_two_complete_peds(tmp_path: Path) -> None:
    t = read_ethucy_file(_fixture_file(tmp_path))
    w = protocol_windows(t, EthUcyConfig())
    # 6 starts (0..5) have 20 frames; ped 1 always complete, ped 2 only at start 0,
    # ped 3 never (frame 120 missing inside every window).
    assert [x.start for x in w] == [0]
    np.testing.assert_array_equal(t.ped_ids[w[0].peds], [1, 2])
    w1 = protocol_windows(t, EthUcyConfig(min_peds=1))
    assert [x.start for x in w1] == [0, 1, 2, 3, 4, 5]
    np.testing.assert_array_equal(t.ped_ids[w1[3].peds], [1])


def test_missing_frame_breaks_windows(tmp_path: Path) -> None:
    rows = []
    for ped in (1, 2):
        rows += [r for r in _linear_rows(ped, range(0, 300, 10), ped, 0.0, 1.0, 0.0) if r[0] != 150]
    t = read_ethucy_file(_write(tmp_path / "g.txt", rows))
    starts = [x.start for x in protocol_windows(t, EthUcyConfig())]
    # 30 frames with index 15 missing: no 20 consecutive frames avoid it.
    assert starts == []
    rows = []
    for ped in (1, 2):
        rows += [r for r in _linear_rows(ped, range(0, 450, 10), ped, 0.0, 1.0, 0.0) if r[0] != 150]
    t = read_ethucy_file(_write(tmp_path / "h.txt", rows))
    assert [x.start for x in protocol_windows(t, EthUcyConfig())] == list(range(16, 26))


def test_scene_sample_frame_arrays_labels_and_meta(tmp_path: Path) -> None:
    _fixture_file(tmp_path)
    ds = load_ethucy(tmp_path, "scene", "test")
    assert isinstance(ds, EthUcyScenes) and len(ds) == 1 and ds.num_pedestrians == 2
    s = ds[0]
    # Origin = mean of ped 1 (0, 0) and ped 2 (5, 5) at the first frame; no rotation.
    np.testing.assert_allclose(s.world_from_local, [[1, 0, 2.5], [0, 1, 2.5], [0, 0, 1]])
    assert s.past_xy_m.shape == (2, 8, 2) and s.future_xy_m.shape == (2, 12, 2)
    np.testing.assert_allclose(s.past_xy_m[0, :, 0], np.arange(8) - 2.5)
    np.testing.assert_allclose(s.future_xy_m[1, -1], [2.5, 2.5 - 0.5 * 19])
    assert s.past_valid.all() and s.future_valid.all()
    # Goals: ped 1 moves +12 m in x (right border, middle row) -> 14; ped 2 -6 m in y -> 22.
    np.testing.assert_array_equal(s.zone, [14, 22])
    np.testing.assert_array_equal(s.dest_zone, [-1, -1])
    np.testing.assert_array_equal(s.agent_class, [AgentClass.PEDESTRIAN] * 2)
    assert s.meta["tau"] == 8 and s.meta["delta"] == 12 and s.meta["dt_s"] == 0.4
    assert s.meta["agent_ids"] == [1, 2] and s.meta["t0_frame"] == 70
    assert s.meta["num_goals"] == 25 and s.meta["zones_derived"] is True
    assert s.bev.shape == (8, 3, 160, 160) and s.bev.dtype == np.float32
    assert s.static_map.shape == (1, 160, 160) and not s.static_map.any()
    assert not s.nondrivable.any()


def test_bev_discs_at_pedestrian_positions_including_bystanders(tmp_path: Path) -> None:
    _fixture_file(tmp_path)
    cfg = EthUcyConfig()
    s = load_ethucy(tmp_path, "scene", "test", cfg)[0]
    g = cfg.grid

    def cell(x: float, y: float) -> tuple[int, int]:  # local metres -> (row, col)
        return int(np.floor(g.size_px / 2 - y / g.res_m)), int(
            np.floor(g.size_px / 2 + x / g.res_m)
        )

    r, c = cell(-2.5, -2.5)  # ped 1 at frame 0
    assert s.bev[0, 0, r, c] == pytest.approx((1.7 + 1.0) / 5.0)  # sim.bev z range -1..4 m
    assert s.bev[0, 1, r, c] == pytest.approx(0.22)
    assert s.bev[0, 2, r, c] == pytest.approx(np.log(16) / np.log(64), rel=1e-6)
    # A 0.3 m disc at 0.25 m cells covers the centre cell and its 4-neighbours' centres
    # within 0.3 m; cells 2 away are empty.
    assert s.bev[0, 0, r, c + 2] == 0.0 and s.bev[0, 0, r + 2, c] == 0.0
    rb, cb = cell(-0.5, -0.5)  # bystander (2, 2) world at frame 30 -> index 3
    assert s.bev[3, 0, rb, cb] > 0 and s.bev[2, 0, rb, cb] == 0
    # ped 3 (not a target, frame 120 missing) is drawn too: (-3, 0) world
    r3, c3 = cell(-5.5, -2.5)
    assert s.bev[:, 0, r3, c3].all()
    # Trajectory-only config skips the raster.
    s2 = load_ethucy(tmp_path, "scene", "test", trajectory_only(cfg))[0]
    assert s2.bev.shape == (8, 3, 0, 0)
    np.testing.assert_array_equal(s2.past_xy_m, s.past_xy_m)


def test_split_resolution_errors(tmp_path: Path) -> None:
    _fixture_file(tmp_path)
    assert [p.name for p in ethucy_split_files(tmp_path, "scene", "test")] == ["f.txt"]
    assert ethucy_split_files(tmp_path / "scene" / "test" / "f.txt", "x", "test")[0].name == "f.txt"
    with pytest.raises(DataNotFoundError, match="'nope'.*folders there: \\['scene'\\]"):
        ethucy_split_files(tmp_path, "nope", "test")
    with pytest.raises(ValueError, match="unknown ETH/UCY split 'dev'"):
        ethucy_split_files(tmp_path, "scene", "dev")


# -- goals ---------------------------------------------------------------------------------------


def test_grid_goal_labels() -> None:
    disp = np.array([[0, 0], [5, 0], [-5, 0], [0, 5], [0, -5], [1.5, 0], [0.99, -0.99], [-9, 9]])
    np.testing.assert_array_equal(grid_goal_from_displacement(disp), [12, 14, 10, 2, 22, 13, 12, 0])
    centres = grid_goal_centres()
    np.testing.assert_array_equal(grid_goal_from_displacement(centres), np.arange(25))
    past = np.zeros((3, 8, 2))
    past_valid = np.ones((3, 8), bool)
    past_valid[1] = False
    fut = np.zeros((3, 12, 2))
    fut[0, 5] = [3.5, 0.0]
    fut_valid = np.zeros((3, 12), bool)
    fut_valid[0, :6] = True  # last valid future step is index 5
    fut_valid[1] = True
    np.testing.assert_array_equal(grid_goal_label(past, past_valid, fut, fut_valid), [14, -1, -1])


# -- protocol ------------------------------------------------------------------------------------


def test_const_vel_from_last_two_observations() -> None:
    past = np.zeros((2, 8, 2))
    past[0, :, 0] = np.arange(8) ** 2  # accelerating: last step 49 - 36 = 13
    past[1, :, 1] = np.arange(8) * 0.5
    valid = np.ones((2, 8), bool)
    valid[1, 7] = False  # last obs missing: velocity 0.5/step from idx 5->6, extrapolate from 6
    pred = const_vel_xy(past, valid, 3)
    np.testing.assert_allclose(pred[0, :, 0], [49 + 13, 49 + 26, 49 + 39])
    np.testing.assert_allclose(pred[1, :, 1], [3.0 + 1.0, 3.0 + 1.5, 3.0 + 2.0])


def test_min_ade_fde_takes_each_minimum_separately() -> None:
    true = np.zeros((1, 2, 2))
    pred = np.zeros((1, 2, 2, 2))
    pred[0, 0] = [[0, 0], [4, 0]]  # ADE 2, FDE 4
    pred[0, 1] = [[3, 0], [3, 0]]  # ADE 3, FDE 3
    ade, fde = min_ade_fde(pred, true)
    assert ade[0] == pytest.approx(2.0) and fde[0] == pytest.approx(3.0)
    with pytest.raises(ValueError, match="predictions must be"):
        min_ade_fde(pred[0], true)


def test_evaluate_samples_const_vel_exact_on_linear_tracks(tmp_path: Path) -> None:
    rows = []
    for ped in range(3):
        rows += _linear_rows(ped, range(0, 300, 10), ped, 0.0, 0.3 * ped, 0.2)
    _write(tmp_path / "lin" / "test" / "a.txt", rows)
    ds = load_ethucy(tmp_path, "lin", "test", trajectory_only())
    res = evaluate_samples(ds, const_vel_predict, scene="lin", progress=False)
    assert res.num_windows == 11 and res.num_peds == 33
    # float32 sample coordinates: exact up to float32 rounding.
    assert res.ade_m == pytest.approx(0.0, abs=1e-5) and res.fde_m == pytest.approx(0.0, abs=1e-5)
    too_many = lambda s: np.zeros((s.num_agents, 21, 12, 2))  # noqa: E731
    with pytest.raises(ValueError, match="best-of-20 allows <= 20"):
        evaluate_samples(ds, too_many, progress=False)
    stand = lambda s: np.repeat(s.past_xy_m[:, -1:], 12, axis=1)  # noqa: E731
    res = evaluate_samples(ds, stand, progress=False)
    # ped p moves hypot(0.3p, 0.2) per step: FDE = 12 * that, ADE = 6.5 * that, mean over p.
    step = np.hypot(0.3 * np.arange(3), 0.2)
    assert res.fde_m == pytest.approx(12 * step.mean(), rel=1e-6)
    assert res.ade_m == pytest.approx(6.5 * step.mean(), rel=1e-6)


def test_average_row_is_unweighted_mean() -> None:
    from drogon.data.protocol import SceneResult

    avg = average_row([SceneResult("a", 1.0, 2.0, 10, 1), SceneResult("b", 3.0, 4.0, 1000, 9)])
    assert (avg.ade_m, avg.fde_m, avg.num_peds, avg.num_windows) == (2.0, 3.0, 1010, 10)


@pytest.mark.skipif(not REAL.is_dir(), reason=f"ETH/UCY files not at {REAL}")
def test_const_vel_reproduces_reference_on_real_files() -> None:
    rows = evaluate_ethucy(REAL, const_vel_predict, config=trajectory_only(), progress=False)
    avg = rows[-1]
    assert avg.scene == "average"
    assert avg.ade_m == pytest.approx(0.52, abs=0.005) and avg.fde_m == pytest.approx(
        1.14, abs=0.005
    )
    assert [r.num_peds for r in rows[:5]] == [181, 1053, 24334, 2253, 5833]


# -- DROGON-E folds ------------------------------------------------------------------------------


def test_fold_config_reads_the_layout_and_checks_a_mismatch(tmp_path: Path) -> None:
    from drogon.data.protocol import FoldConfigError, check_config_for_sample, fold_config

    _fixture_file(tmp_path)
    s = load_ethucy(tmp_path, "scene", "test")[0]
    run = fold_config("small", "drogon-e", {"max_steps": 3}, s)
    assert run.run.max_steps == 3
    cfg = run.model
    assert (cfg.tau, cfg.delta, cfg.dt_s, cfg.grid_size_px, cfg.grid_res_m) == (
        8,
        12,
        0.4,
        160,
        0.25,
    )
    assert (cfg.out_step, cfg.out_res_m) == (3, 1.0)
    # a sample rasterized at another resolution no longer fits this config
    other = load_ethucy(tmp_path, "scene", "test", EthUcyConfig(grid=BevGrid(160, 0.5)))[0]
    with pytest.raises(FoldConfigError, match=r"grid_res_m=0.25 \(the samples have 0.5\)"):
        check_config_for_sample(cfg, other)
    with pytest.raises(FoldConfigError, match=r"delta=12 \(the samples have 8\)"):
        check_config_for_sample(
            cfg, load_ethucy(tmp_path, "scene", "test", EthUcyConfig(pred_len=8))[0]
        )


def test_fold_checkpoints_place_each_run_on_its_scene(tmp_path: Path) -> None:
    from drogon.checkpoint import save_model
    from drogon.data.protocol import fold_checkpoints, fold_config
    from drogon.model import Drogon

    _fixture_file(tmp_path)
    model = Drogon(
        fold_config("small", "drogon-e", {}, load_ethucy(tmp_path, "scene", "test")[0]).model
    )
    a = save_model(tmp_path / "runs" / "eth" / "model.safetensors", model, {"data": "ethucy:x#eth"})
    b = save_model(tmp_path / "loose" / "model.safetensors", model, {"data": "ethucy:x"})
    assert fold_checkpoints([str(a.parent)]) == {"eth": a}
    assert fold_checkpoints([str(tmp_path / "runs")]) == {"eth": a}
    assert fold_checkpoints([str(b)], ["zara2"]) == {"zara2": b}
    assert fold_checkpoints([f"hotel={b}"]) == {"hotel": b}
    with pytest.raises(ValueError, match="records no ETH/UCY fold"):
        fold_checkpoints([str(b)])
    with pytest.raises(ValueError, match="eth already has checkpoint"):
        fold_checkpoints([str(a), f"eth={b}"])
    with pytest.raises(ValueError, match="unknown ETH/UCY scene 'mars'"):
        fold_checkpoints([f"mars={b}"])
