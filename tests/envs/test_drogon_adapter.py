"""The DROGON adapter without SUMO: frame sources, checkpoint checks, the import graph."""

from __future__ import annotations

import subprocess
import sys


def test_predictor_modules_do_not_import_the_registry():
    code = "import sys, envs.oracle, envs.drogon_adapter; print('envs.predictors' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_registry_keeps_the_prediction_names():
    import envs.prediction as p
    import envs.predictors as r

    for name in ("WorldPrediction", "resample_time", "NUM_ZONES", "pad_intention"):
        assert getattr(r, name) is getattr(p, name)
