#!/usr/bin/env bash
# Ship a training run's best checkpoint and remake every figure that depends on it.
#
#   nohup bench/refresh_drogon.sh > runs/refresh_drogon.log 2>&1 &
#
# Steps (each prints a start line; about 2 hours on 2 idle cores, the closed loop being
# most of it):
#   1. copy RUN/best/{model.safetensors,config.json}, RUN/splits.json and RUN/state.pt
#      (the resume state) into CKPT;
#   2. held-out evaluation (bench/results/heldout_drogon.json);
#   3. latent report (merged into bench/results/latent_heldout.json) and its figure;
#   4. the learning curve (bench/results/training_curve.json, docs/img/learning_curve.png);
#   5. inference latency (bench_inference_v2.json, and the inference / drogon bench rows);
#   6. the 200-episode closed-loop suite, and DROGON's row with analytic frames;
#   7. what is built on the suite's DROGON rows: suite seeds 1 to 4, both paired
#      comparisons, where the time goes (both hold-back files), the predictions inside the
#      loop, both planner sweeps and the DROGON video (the resumable ones start afresh:
#      their recorded settings hold the checkpoint's digest, so a resume is refused);
#   8. the BEV gap with this checkpoint;
#   9. the generated docs (bench/make_docs.py).
# Environment:
#   RUN      training run folder        (default runs/drogon-small-v2)
#   CKPT     shipped checkpoint folder  (default checkpoints/drogon-small)
#   HELDOUT  held-out samples           (default data/heldout30)
#   SKIP     space-separated step numbers to skip, e.g. "8" without the BEV gap sets
set -euo pipefail
cd "$(dirname "$0")/.."
RUN=${RUN:-runs/drogon-small-v2}
CKPT=${CKPT:-checkpoints/drogon-small}
HELDOUT=${HELDOUT:-data/heldout30}
SKIP=" ${SKIP:-} "
PY=.venv/bin/python
DS=.venv/bin/drogon-sim
R=bench/results

step() { echo "== step $1: $2 ($(date -u +%H:%M:%S) UTC)"; }
skip() { [[ "$SKIP" == *" $1 "* ]]; }

for f in "$RUN/best/model.safetensors" "$RUN/best/config.json" "$RUN/splits.json" "$RUN/state.pt"; do
  [ -f "$f" ] || { echo "missing $f: is $RUN a training run with a best checkpoint?" >&2; exit 2; }
done
[ -d "$HELDOUT" ] || { echo "missing $HELDOUT (see docs/drogon.md for the generate command)" >&2; exit 2; }

if ! skip 1; then
  step 1 "ship $RUN/best as $CKPT"
  mkdir -p "$CKPT"
  cp "$RUN/best/model.safetensors" "$RUN/best/config.json" "$RUN/splits.json" "$RUN/state.pt" "$CKPT/"
fi
if ! skip 2; then
  step 2 "held-out evaluation"
  $DS evaluate --ckpt "$CKPT" --ckpt checkpoints/drogon-small-v1 --data "$HELDOUT" --split all \
    --every 5 --threads 2 --json "$R/heldout_drogon.json"
fi
if ! skip 3; then
  step 3 "latent"
  $DS latent --ckpt "$CKPT" --data "$HELDOUT" --split all --every 5 --threads 2 \
    --json "$R/latent_current.tmp.json" --png docs/img/latent_spread.png
  $PY - "$R/latent_current.tmp.json" "$R/latent_heldout.json" <<'EOF'
import json, pathlib, sys
new, merged = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2])
out = json.loads(merged.read_text()) if merged.exists() else {}
out["DROGON (current)"] = json.loads(new.read_text())
merged.write_text(json.dumps(out, indent=1, sort_keys=True))
new.unlink()
EOF
fi
if ! skip 4; then
  step 4 "learning curve"
  $DS curve "$RUN" --png docs/img/learning_curve.png --json "$R/training_curve.json"
fi
if ! skip 5; then
  step 5 "inference latency"
  $PY bench/bench_inference.py --ckpt "$CKPT" --agents 16 --threads 1 --json "$R/bench_inference_v2.json"
  $DS bench --only inference,drogon --json "$R/bench.json" --update --out "$R/bench.md"
fi
if ! skip 6; then
  step 6 "closed-loop suite (200 episodes per pair) and DROGON with analytic frames"
  $DS closed-loop --planner idm,prediction --predictor const-vel,oracle,drogon \
    --scenarios urban-4way-signal,priority-4way --episodes 100 --seed 0 --workers 2 --samples 20 \
    --env-config '{"time_limit_s": 40}' --by-scenario --plot docs/img/closed_loop_suite.png \
    --json "$R/closed_loop_suite.json"
  $DS closed-loop --planner prediction --predictor drogon --frames analytic \
    --scenarios urban-4way-signal,priority-4way --episodes 100 --seed 0 --workers 2 --samples 20 \
    --env-config '{"time_limit_s": 40}' --by-scenario --json "$R/closed_loop_drogon_analytic.json"
fi
if ! skip 7; then
  step 7 "closed loop built on the suite: seeds 1 to 4, paired, hold-back, in-loop, sweeps, video"
  for s in 1 2 3 4; do
    $DS closed-loop --planner prediction --predictor drogon \
      --scenarios urban-4way-signal,priority-4way --episodes 100 --seed $s --workers 2 \
      --samples 20 --env-config '{"time_limit_s": 40}' --json "$R/closed_loop_suite_seed$s.json" --update
  done
  $DS compare "$R/closed_loop_suite.json" "$R/closed_loop_suite_seed1.json" "$R/closed_loop_suite_seed2.json" \
    "$R/closed_loop_suite_seed3.json" "$R/closed_loop_suite_seed4.json" \
    --a prediction:const-vel --b prediction:drogon --by-scenario \
    --plot docs/img/closed_loop_paired.png --json "$R/closed_loop_paired.json"
  $DS compare "$R/closed_loop_suite.json" "$R/closed_loop_suite_seed3.json" "$R/closed_loop_suite_seed4.json" \
    --a prediction:const-vel --b prediction:drogon --json "$R/closed_loop_paired_held_out.json"
  rm -f "$R/closed_loop_hold_back.json" "$R/closed_loop_hold_back_model.json" \
    "$R/closed_loop_body_margin.json" "$R/closed_loop_risk_sweep.json"
  $PY bench/hold_back.py --scenarios urban-4way-signal,priority-4way --episodes 100 \
    --predictors const-vel,drogon --json "$R/closed_loop_hold_back.json"
  $PY bench/hold_back.py --scenarios urban-4way-signal,priority-4way --episodes 100 \
    --predictors const-vel,drogon --predictor-config '{"drogon": {"standing": "model"}}' \
    --json "$R/closed_loop_hold_back_model.json"
  $PY bench/in_loop_accuracy.py --scenarios urban-4way-signal,priority-4way --episodes 5 \
    --seed 0 --json "$R/in_loop_accuracy.json"
  $PY bench/planner_sweep.py --grid body=boxes,discs --grid safety_margin_m=1.0,0.75,0.5 \
    --json "$R/closed_loop_body_margin.json"
  $PY bench/planner_sweep.py --grid max_risk=0.1,0.2,0.3 --json "$R/closed_loop_risk_sweep.json"
  $DS closed-loop --planner prediction --predictor drogon --scenarios urban-4way-signal \
    --episodes 1 --seed 0 --samples 20 --env-config '{"time_limit_s": 40}' --video docs/img/closed_loop
fi
if ! skip 8; then
  step 8 "BEV gap"
  $PY bench/bev_gap.py --lidar data/bevgap_lidar --analytic data/bevgap_analytic --ckpt "$CKPT" \
    --json "$R/bev_gap.json"
fi
step 9 "docs"
$PY bench/make_docs.py
echo "refresh done ($(date -u +%H:%M:%S) UTC)"
