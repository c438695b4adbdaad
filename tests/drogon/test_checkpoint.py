from __future__ import annotations

import pytest
import torch
from safetensors.torch import save_file

from drogon.batching import collate_scenes
from drogon.checkpoint import CheckpointError, load_model, read_metadata, save_model
from drogon.config import make_config
from drogon.model import Drogon

torch.set_num_threads(1)


@pytest.mark.parametrize("variant", ["drogon", "wo-intention"])
def test_round_trip_reproduces_outputs(tmp_path, scenes, variant):
    torch.manual_seed(1)
    cfg = make_config("small", variant, {"lr": 1e-3})
    model = Drogon(cfg.model).eval()
    batch = collate_scenes(scenes[:2])
    path = save_model(tmp_path / "m.safetensors", model, {"step": 12, "data": "x"})
    loaded, meta = load_model(path)
    assert loaded.cfg == cfg.model and meta["step"] == 12
    a = model.predict(batch, k=5, mode="prob", generator=torch.Generator().manual_seed(3))
    b = loaded.predict(batch, k=5, mode="prob", generator=torch.Generator().manual_seed(3))
    torch.testing.assert_close(a["trajectories_m"], b["trajectories_m"], rtol=0, atol=0)
    assert read_metadata(path)[0] == cfg.model


def test_foreign_files_are_rejected(tmp_path):
    p = tmp_path / "other.safetensors"
    save_file({"w": torch.zeros(2)}, str(p), metadata={"format": "something-else"})
    with pytest.raises(CheckpointError, match="format"):
        load_model(p)
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        load_model(tmp_path / "missing")
