"""Untrusted files: datasets, scenario folders, checkpoints and XML are data, never code.

* no pickle is loaded from a dataset or a checkpoint (a pickle-bearing file is refused and
  its payload never runs);
* names and paths in a dataset's or scenario's metadata cannot leave its folder;
* XML entity bombs and external entities are refused (expat's amplification limit).
"""

from __future__ import annotations

import json
import os
import pyexpat
import re
import shutil
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from sim.dataset import (
    DATASET_JSON,
    SHARD_DIR,
    CorruptShardError,
    DatasetError,
    ShardReader,
    SyntheticDataset,
    check_name,
    sha256_file,
)

REPO = Path(__file__).resolve().parents[2]


# ---------------------------------------------------------------------- dataset metadata
@pytest.mark.parametrize(
    "field, value, match",
    [
        ("scenario", "../../etc", "not a plain name"),
        ("scenario", "/etc/passwd", "not a plain name"),
        ("scenario", "a/b", "not a plain name"),
        ("scenario", "..", "not a plain name"),
        ("scenario", 7, "not a plain name"),
        ("episode", "../x", "non-negative integer 'episode'"),
        ("episode", -1, "non-negative integer 'episode'"),
        ("episode", True, "non-negative integer 'episode'"),
    ],
)
def test_dataset_json_cannot_name_paths_outside_the_dataset(
    tmp_path, write_dataset, field, value, match
):
    root = write_dataset(tmp_path / "ds", n_episodes=2)
    meta = json.loads((root / DATASET_JSON).read_text())
    meta["episodes"][1][field] = value
    (root / DATASET_JSON).write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match=match) as info:
        SyntheticDataset(root)
    assert DATASET_JSON in str(info.value)


def test_dataset_json_that_is_not_json_is_named(tmp_path, write_dataset):
    from drogon.samples import load_samples

    root = write_dataset(tmp_path / "ds", n_episodes=1)
    (root / DATASET_JSON).write_text("{not json")
    with pytest.raises(DatasetError, match=r"dataset\.json is unreadable"):
        load_samples(root)
    (root / DATASET_JSON).write_text(json.dumps({"schema_version": 1, "episodes": {}}))
    with pytest.raises(DatasetError, match="'episodes' must be a list"):
        load_samples(root)


def test_sidecar_cannot_name_a_scenario_outside_the_dataset(tmp_path, write_dataset):
    """A sidecar rewritten with a matching sha256 still cannot point a reader elsewhere."""
    root = write_dataset(tmp_path / "ds", n_episodes=2)
    side_path = root / SHARD_DIR / "ep_000001.json"
    side = json.loads(side_path.read_text())
    side["scenario"] = "../../../etc"
    side_path.write_text(json.dumps(side))
    h5 = side_path.with_suffix(".h5")
    assert side["sha256"] == sha256_file(h5)
    with pytest.raises(DatasetError, match=r"scenario '\.\./\.\./\.\./etc' is not a plain name"):
        ShardReader(h5)
    with pytest.raises(DatasetError, match="not a plain name"):
        SyntheticDataset(root)
    # A sidecar of another episode dropped in place: caught against dataset.json.
    other = json.loads((root / SHARD_DIR / "ep_000000.json").read_text())
    side_path.write_text(json.dumps({**other, "sha256": side["sha256"]}))
    with pytest.raises(CorruptShardError, match="sidecar says scenario 's0' episode 0"):
        SyntheticDataset(root)


def test_check_name_accepts_plain_names():
    for ok in ("t-junction", "random-0001", "urban 4way", "a.b"):
        assert check_name(ok, "scenario", "x.json") == ok
    for bad in ("", ".", "..", "a/b", "a\\b", "/abs", "x\0y", None, 3):
        with pytest.raises(DatasetError, match="x.json: scenario"):
            check_name(bad, "scenario", "x.json")


# ---------------------------------------------------------------------- scenario folders
@pytest.fixture(scope="module")
def built_scenario(tmp_path_factory):
    from sim.generate import resolve_scenarios

    root = tmp_path_factory.mktemp("built")
    (files,) = resolve_scenarios("t-junction", root, seed=0)
    return files.root


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


@pytest.mark.sumo
def test_scenario_folder_cannot_write_or_read_outside_itself(
    tmp_path, built_scenario, fast_generate_config
):
    from sim.generate import generate

    cfg = fast_generate_config()
    # A scenario.json whose name would make generate copy the folder outside the dataset.
    evil = _copy(built_scenario, tmp_path / "in" / "evil")
    manifest = json.loads((evil / "scenario.json").read_text())
    (evil / "scenario.json").write_text(json.dumps({**manifest, "name": "../../escaped"}))
    with pytest.raises(DatasetError, match=r"scenario name '\.\./\.\./escaped' is not a plain"):
        generate(str(evil), 1, tmp_path / "out", config=cfg, progress=False)
    assert not (tmp_path / "escaped").exists() and not (tmp_path / "out" / "escaped").exists()

    # A manifest naming a file outside the folder.
    (evil / "scenario.json").write_text(json.dumps({**manifest, "routes": "../../x.rou.xml"}))
    with pytest.raises(DatasetError, match="escapes the scenario folder"):
        generate(str(evil), 1, tmp_path / "out2", config=cfg, progress=False)

    # A symlink inside the folder pointing outside it.
    (evil / "scenario.json").write_text(json.dumps(manifest))
    outside = tmp_path / "secret.xml"
    outside.write_text("<routes/>")
    routes = evil / manifest["routes"]
    routes.unlink()
    routes.symlink_to(outside)
    with pytest.raises(DatasetError, match="escapes the scenario folder"):
        generate(str(evil), 1, tmp_path / "out3", config=cfg, progress=False)


@pytest.mark.sumo
@pytest.mark.parametrize(
    "option",
    [
        '<output><fcd-output value="../../owned.xml"/></output>',
        '<output><summary-output value="/tmp/owned.xml"/></output>',
        '<report><log value="../owned.log"/></report>',
        '<input><additional-files value="ok.add.xml,../../../etc/x.xml"/></input>',
    ],
)
def test_sumocfg_cannot_name_files_outside_the_scenario(tmp_path, built_scenario, option):
    from sim.generate import check_sumocfg_paths, generate

    evil = _copy(built_scenario, tmp_path / "evil")
    cfg_path = evil / json.loads((evil / "scenario.json").read_text())["sumocfg"]
    text = cfg_path.read_text().replace("</configuration>", option + "</configuration>")
    cfg_path.write_text(text)
    with pytest.raises(DatasetError, match="outside the scenario folder"):
        check_sumocfg_paths(cfg_path, evil)
    with pytest.raises(DatasetError, match=r"option <[a-z-]+> names"):
        generate(str(evil), 1, tmp_path / "out", progress=False)
    assert not list(tmp_path.rglob("owned.*"))
    # The unchanged config passes.
    check_sumocfg_paths(built_scenario / cfg_path.name, built_scenario)


# ---------------------------------------------------------------------- pickles
class Payload:
    """Unpickling this creates ``marker``: proof that pickled code ran."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.mkdir, (str(self.marker),))


def test_pickle_bearing_training_state_is_refused(tmp_path, tiny_config):
    from drogon.checkpoint import CheckpointError, load_state

    marker = tmp_path / "pwned"
    path = tmp_path / "state.pt"
    torch.save({"config": tiny_config().to_json(), "x": Payload(marker)}, path)
    with pytest.raises(CheckpointError, match=r"state\.pt.*only tensors and plain containers"):
        load_state(path)
    assert not marker.exists()


def test_pickle_bearing_model_checkpoint_is_refused(tmp_path):
    from drogon.checkpoint import CheckpointError, load_model
    from drogon.predictor import DrogonPredictor

    marker = tmp_path / "pwned"
    path = tmp_path / "model.safetensors"  # a torch pickle under the expected name
    torch.save({"w": torch.zeros(2), "x": Payload(marker)}, path)
    with pytest.raises(CheckpointError, match="not a readable safetensors file"):
        load_model(path)
    with pytest.raises(CheckpointError, match="not a readable safetensors file"):
        DrogonPredictor.from_checkpoint(tmp_path)
    assert not marker.exists()


def test_pickle_bearing_npz_sample_is_refused(tmp_path, make_sample):
    from drogon.samples import SampleFileError, load_samples, save_sample_npz

    marker = tmp_path / "pwned"
    root = tmp_path / "npz"
    root.mkdir()
    save_sample_npz(root / "sample_000000.npz", make_sample(2, 0))
    good = dict(np.load(root / "sample_000000.npz"))
    good["meta"] = np.array([Payload(marker)], dtype=object)
    np.savez(root / "sample_000001.npz", **good)
    ds = load_samples(root)
    assert ds[0].num_agents == 2
    with pytest.raises(SampleFileError, match=r"sample_000001\.npz.*allow_pickle=False"):
        ds[1]
    assert not marker.exists()


def _call_args(text: str, start: int) -> str:
    """The argument text of a call whose ``(`` ends just before ``start``."""
    depth = 1
    for i in range(start, len(text)):
        depth += {"(": 1, ")": -1}.get(text[i], 0)
        if depth == 0:
            return text[start:i]
    return text[start:]


def test_no_code_path_unpickles():
    """Static audit: every torch.load is weights_only=True; no pickle/np.load with pickles."""
    bad = []
    for pkg in ("scenarios", "sim", "drogon", "envs", "bench"):
        for p in sorted((REPO / pkg).rglob("*.py")):
            text = p.read_text()
            for m in re.finditer(r"torch\.load\(", text):
                args = _call_args(text, m.end())
                if "weights_only=True" not in args:
                    bad.append(f"{p.relative_to(REPO)}: torch.load({args})")
            for pat in (r"^\s*import (c?pickle|dill|joblib)", r"allow_pickle\s*=\s*True",
                        r"yaml\.(unsafe_)?load\(", r"pd\.read_pickle"):  # fmt: skip
                for m in re.finditer(pat, text, re.M):
                    bad.append(f"{p.relative_to(REPO)}: {m.group(0).strip()}")
    assert not bad, "unpickling code paths:\n" + "\n".join(bad)


# ---------------------------------------------------------------------- XML
def billion_laughs(root_tag: str, levels: int = 10) -> str:
    doc = '<?xml version="1.0"?>\n<!DOCTYPE lolz [\n <!ENTITY lol0 "lol">\n'
    for i in range(1, levels):
        doc += f' <!ENTITY lol{i} "' + f"&lol{i - 1};" * 10 + '">\n'
    return doc + f']>\n<{root_tag}><tag k="type" v="&lol{levels - 1};"/></{root_tag}>\n'


def test_expat_limits_entity_amplification():
    """The XML readers rely on expat >= 2.4 refusing entity bombs (billion laughs)."""
    major, minor, _ = (int(x) for x in pyexpat.EXPAT_VERSION.split("_")[1].split("."))
    assert (major, minor) >= (2, 4), pyexpat.EXPAT_VERSION


def _entity_bomb_readers(tmp_path):
    from drogon.data.errors import DataFormatError
    from drogon.data.lanelet import read_lanelet_map
    from scenarios.netgeom import read_net
    from sim.generate import check_sumocfg_paths

    return [
        ("map.osm", "osm", read_lanelet_map, DataFormatError),
        ("n.net.xml", "net", read_net, ValueError),
        ("s.sumocfg", "configuration", lambda p: check_sumocfg_paths(p, tmp_path), DatasetError),
    ]


def test_xml_entity_bomb_is_refused(tmp_path):
    for name, root_tag, reader, err in _entity_bomb_readers(tmp_path):
        p = tmp_path / name
        p.write_text(billion_laughs(root_tag))
        with pytest.raises(err, match="amplification"):
            reader(p)


@pytest.mark.timing
def test_xml_entity_bomb_is_refused_quickly(tmp_path):
    for name, root_tag, reader, err in _entity_bomb_readers(tmp_path):
        p = tmp_path / name
        p.write_text(billion_laughs(root_tag))
        t0 = time.perf_counter()
        with pytest.raises(err, match="amplification"):
            reader(p)
        assert time.perf_counter() - t0 < 2.0, name


def test_xml_external_entities_are_not_resolved(tmp_path):
    from drogon.data.errors import DataFormatError
    from drogon.data.lanelet import read_lanelet_map

    secret = tmp_path / "secret.txt"
    secret.write_text("TOP-SECRET")
    for body in (
        f'<!DOCTYPE osm [<!ENTITY e SYSTEM "file://{secret}">]>'
        '<osm><node id="1"><tag k="local_x" v="&e;"/><tag k="local_y" v="0"/></node></osm>',
        f'<!DOCTYPE osm [<!ENTITY e SYSTEM "file://{secret}">]><osm>&e;<node id="1"/></osm>',
    ):
        p = tmp_path / "map.osm"
        p.write_text(body)
        with pytest.raises(DataFormatError, match="entity") as info:
            read_lanelet_map(p)
        assert "TOP-SECRET" not in str(info.value)
