from __future__ import annotations

import json

import pytest
import torch
from click.testing import CliRunner

from app.cli import main
from drogon.checkpoint import CheckpointError, load_model, load_state, save_model
from drogon.config import DrogonConfig, parse_overrides
from drogon.finetune import FinetuneError, _ReadOnce, finetune, finetune_config
from drogon.model import Drogon
from drogon.samples import write_npz_dataset
from drogon.selection import SelectionError, select_samples
from drogon.stages import STAGES, StageError, freeze_stages, stage_modules, train_mode
from drogon.train import TrainError, lr_factor, train

torch.set_num_threads(1)

ALL_TRAIN = {"split_fractions": [1.0, 0.0, 0.0]}


@pytest.fixture(scope="module")
def tiny_data(tiny):
    _, scene = tiny
    return [scene(s, n_scenarios=4) for s in range(8)]


@pytest.fixture(scope="module")
def source(tmp_path_factory, tiny):
    """A tiny 'pretrained' checkpoint (random weights, seed 123) with its run config in
    the meta, as training writes it."""
    cfg_fn, _ = tiny
    torch.manual_seed(123)
    path = tmp_path_factory.mktemp("src") / "src.safetensors"
    cfg = cfg_fn(exclude_controls=("all_way_stop",), kl_free_bits=0.2)
    return save_model(path, Drogon(cfg.model), {"step": 9, "config": cfg.to_dict()})


def _params(model: torch.nn.Module, prefix: str) -> dict[str, torch.Tensor]:
    return {k: v for k, v in model.state_dict().items() if k.startswith(prefix)}


def test_frozen_stage_keeps_its_weights_while_the_rest_trains(tmp_path, source, tiny_data):
    cfg = finetune_config(source, ALL_TRAIN, freeze=["relational"], lr=0.01, steps=3)
    assert cfg.train.freeze == ("relational",) and cfg.train.lr == 0.01
    assert cfg.data.exclude_controls == ()  # the pretraining data's selection: not inherited
    assert cfg.loss.kl_free_bits == 0.2  # the pretraining run's loss: inherited
    summary = finetune(source, tiny_data, tmp_path / "ft", cfg, device="cpu", progress=False)
    assert summary["step"] == 3
    src, _ = load_model(source)
    tuned, meta = load_model(tmp_path / "ft")
    assert meta["frozen"] == ["relational"] and meta["init_from"] == str(source)
    assert 0 < meta["trainable_parameters"] < meta["parameters"]
    for name, p in _params(src, "stage1.").items():
        torch.testing.assert_close(tuned.state_dict()[name], p, rtol=0, atol=0, msg=name)
    moved = [
        k for k, p in _params(src, "decoder.").items() if not torch.equal(p, tuned.state_dict()[k])
    ]
    assert len(moved) == len(_params(src, "decoder."))
    # the optimiser state holds only the trainable parameters
    state = load_state(tmp_path / "ft" / "state.pt")
    n_trainable = sum(1 for n, _ in src.named_parameters() if not n.startswith("stage1."))
    assert len(state["optimizer"]["state"]) == n_trainable


def test_frozen_modules_stay_in_eval_mode(tiny):
    cfg_fn, _ = tiny
    model = Drogon(cfg_fn().model)
    frozen = freeze_stages(model, ["stems", "cvae"])
    train_mode(model, frozen)
    assert not model.stage1.bev_stem.training and not model.stage1.map_stem.training
    assert not model.posterior.training and not model.f_mask.training
    assert model.stage1.conv3d.training and model.decoder.training and model.training
    assert not any(p.requires_grad for p in model.posterior.parameters())
    assert all(p.requires_grad for p in model.decoder.parameters())


def test_unknown_and_missing_stages_are_named(tiny, source):
    cfg_fn, _ = tiny
    with pytest.raises(StageError, match=r"unknown stage\(s\) \['encoder'\].*relational"):
        finetune_config(source, freeze=["encoder"])
    with pytest.raises(StageError, match="'intention' has no module in a 'wo-intention'"):
        stage_modules(Drogon(cfg_fn("wo-intention").model), ["intention"])
    assert set(STAGES) == {"stems", "relational", "past", "intention", "cvae", "decoder"}


def test_another_architecture_is_a_clear_error(tmp_path, tiny, source, tiny_data):
    cfg_fn, _ = tiny
    with pytest.raises(FinetuneError, match=r"changes the architecture.*d: 16 -> 8"):
        finetune_config(source, {"d": 8})
    # a checkpoint whose weights do not fit its own config
    from safetensors.torch import load_file, save_file

    small = save_model(tmp_path / "small.safetensors", Drogon(cfg_fn(d=8).model))
    fake = tmp_path / "mislabelled.safetensors"
    md = {"format": "drogon-sim/model/1", "drogon_config": cfg_fn().model.to_json(), "meta": "{}"}
    save_file(load_file(str(small)), str(fake), md)
    cfg = finetune_config(fake, ALL_TRAIN, steps=1)
    with pytest.raises(CheckpointError, match="weights do not match the config"):
        finetune(fake, tiny_data, tmp_path / "x", cfg, device="cpu", progress=False)
    # a run folder that holds a run of another architecture
    train(
        cfg_fn(d=8, max_steps=1, split_fractions=(1.0, 0.0, 0.0)),
        tiny_data,
        tmp_path / "o",
        device="cpu",
        progress=False,
    )
    with pytest.raises(TrainError, match="another config"):
        finetune(
            source,
            tiny_data,
            tmp_path / "o",
            finetune_config(source, ALL_TRAIN, steps=1),
            device="cpu",
            progress=False,
        )


def test_resume_after_a_kill_matches_one_run(tmp_path, source, tiny_data):
    cfg = finetune_config(
        source,
        {**ALL_TRAIN, "ckpt_every": 2},
        freeze=["stems"],
        lr=0.005,
        schedule="step",
        warmup_steps=1,
        steps=4,
    )
    a = finetune(
        source, tiny_data, tmp_path / "a", cfg, device="cpu", progress=False, stop_after_steps=2
    )
    assert (a["step"], a["finished"]) == (2, False)
    b = finetune(source, tiny_data, tmp_path / "a", cfg, device="cpu", progress=False)
    assert (b["step"], b["finished"]) == (4, True)
    finetune(source, tiny_data, tmp_path / "c", cfg, device="cpu", progress=False)
    wa, _ = load_model(tmp_path / "a")
    wc, _ = load_model(tmp_path / "c")
    for (name, p), q in zip(wa.state_dict().items(), wc.state_dict().values(), strict=True):
        torch.testing.assert_close(p, q, msg=name, atol=1e-6, rtol=1e-5)


def test_lr_schedules():
    base = {"max_steps": 100, "warmup_steps": 10, "lr_min_ratio": 0.1}
    const = DrogonConfig.from_dict({**base, "lr_schedule": "constant"})
    assert [lr_factor(s, const) for s in (0, 9, 10, 99)] == [0.1, 1.0, 1.0, 1.0]
    step = DrogonConfig.from_dict(
        {**base, "lr_schedule": "step", "lr_step_every": 30, "lr_step_gamma": 0.5}
    )
    assert [lr_factor(s, step) for s in (10, 39, 40, 70, 99, 100)] == [
        1.0,
        1.0,
        0.5,
        0.25,
        0.25,
        0.125,
    ]
    cos = DrogonConfig.from_dict(base)
    assert lr_factor(10, cos) == 1.0 and lr_factor(100, cos) == pytest.approx(0.1)
    with pytest.raises(ValueError, match="unknown lr_schedule 'linear'"):
        DrogonConfig.from_dict({"lr_schedule": "linear"})


def _dataset_with_specs(tmp_path, scenes, kinds: dict[str, str]):
    """An in-memory sample list under a folder that has scenarios/<name>/spec.json."""
    for name, kind in kinds.items():
        d = tmp_path / "scenarios" / name
        d.mkdir(parents=True)
        (d / "spec.json").write_text(json.dumps({"name": name, "control": {"kind": kind}}))

    class Data(list):
        root = tmp_path

    return Data(scenes)


def test_select_by_scenario_and_control(tmp_path, tiny_data):
    kinds = {
        "cross-0": "all_way_stop",
        "cross-1": "priority",
        "cross-2": "traffic_light",
        "cross-3": "all_way_stop",
    }
    data = _dataset_with_specs(tmp_path, tiny_data, kinds)
    names = [s.meta["scenario"] for s in tiny_data]

    def kept(**sel):
        sub = select_samples(data, DrogonConfig.from_dict(sel).data)
        return sorted({sub[i].meta["scenario"] for i in range(len(sub))}), len(sub)

    assert select_samples(data, DrogonConfig().data) is data
    assert kept(exclude_controls="all_way_stop") == (
        ["cross-1", "cross-2"],
        sum(n in ("cross-1", "cross-2") for n in names),
    )
    assert kept(include_controls=["all_way_stop"])[0] == ["cross-0", "cross-3"]
    assert kept(exclude_scenarios="cross-0,cross-1")[0] == ["cross-2", "cross-3"]
    assert kept(include_scenarios=["cross-3", "cross-1"], exclude_controls=["priority"])[0] == [
        "cross-3"
    ]
    with pytest.raises(SelectionError, match=r"unknown control kind\(s\) \['stop'\]"):
        kept(exclude_controls="stop")
    with pytest.raises(SelectionError, match=r"\['cross-9'\] that the data does not hold"):
        kept(include_scenarios="cross-9")
    with pytest.raises(SelectionError, match="leaves no sample"):
        kept(include_controls="right_before_left")
    with pytest.raises(SelectionError, match="control kind of scenario"):
        select_samples(
            list(tiny_data), DrogonConfig.from_dict({"exclude_controls": "priority"}).data
        )
    assert parse_overrides(["exclude_controls=a,b"]) == {"exclude_controls": "a,b"}
    assert DrogonConfig.from_dict({"exclude_controls": "a, b"}).data.exclude_controls == ("a", "b")


def test_train_leaves_excluded_scenarios_out(tmp_path, tiny, tiny_data):
    cfg_fn, _ = tiny
    data = _dataset_with_specs(
        tmp_path / "d",
        tiny_data,
        {
            "cross-0": "all_way_stop",
            "cross-1": "priority",
            "cross-2": "priority",
            "cross-3": "all_way_stop",
        },
    )
    cfg = cfg_fn(max_steps=1, split_fractions=(1.0, 0.0, 0.0), exclude_controls=("all_way_stop",))
    train(cfg, data, tmp_path / "r", device="cpu", progress=False)
    splits = json.loads((tmp_path / "r" / "splits.json").read_text())
    assert splits["train"] == ["cross-1", "cross-2"]
    _, meta = load_model(tmp_path / "r")
    assert meta["num_train_samples"] == sum(
        s.meta["scenario"] in ("cross-1", "cross-2") for s in tiny_data
    )


def test_read_once_reads_every_sample_once(tiny_data):
    reads = []

    class Counting(list):
        def __getitem__(self, i):
            reads.append(i)
            return super().__getitem__(i)

    cache = _ReadOnce(Counting(tiny_data), progress=False)
    names = [cache.scenario_of(i) for i in range(len(cache))]
    cache[3]
    assert sorted(reads) == list(range(len(tiny_data)))
    assert names == [s.meta["scenario"] for s in tiny_data]


def test_cli_finetunes_tiny_samples_and_resumes(tmp_path, source, tiny_data):
    data = write_npz_dataset(tmp_path / "data", tiny_data)

    def invoke(steps="2", freeze="stems,past", *extra):
        args = ["finetune", "--from", str(source), "--data", str(data), "--out"]
        args += [str(tmp_path / "run"), "--freeze", freeze, "--lr", "0.001", "--schedule"]
        args += ["constant", "--warmup-steps", "1", "--steps", steps, "--set"]
        args += ["split_fractions=[1,0,0]", "--threads", "1", "--no-progress", *extra]
        return CliRunner().invoke(main, args)

    r = invoke()
    assert r.exit_code == 0, r.output
    assert json.loads(r.output)["step"] == 2
    stored = json.loads((tmp_path / "run" / "config.json").read_text())
    train_part = stored["train"]
    assert train_part["freeze"] == ["stems", "past"] and train_part["lr_schedule"] == "constant"
    assert train_part["lr"] == 0.001 and stored["model"]["d"] == 16  # the ckpt's architecture
    r = invoke("3")
    assert r.exit_code == 0, r.output
    assert json.loads(r.output)["step"] == 3  # resumed: only max_steps changed
    r = invoke("3", "encoder")
    assert r.exit_code == 2 and "unknown stage(s) ['encoder']" in r.output
    r = invoke("3", "stems", "--set", "d=8")
    assert r.exit_code == 2 and "changes the architecture" in r.output
    r = invoke("4", "stems")
    assert r.exit_code == 1 and "another config" in r.output  # freeze differs from the run
