#!/usr/bin/env bash
# Ship a training run's best checkpoint and remake every figure that depends on it.
#
#   nohup bench/refresh_drogon.sh > runs/refresh_drogon.log 2>&1 &
#
# Steps (each prints a start line; about 2.5 hours on 2 idle cores, the closed loop being
# most of it):
#   1. copy RUN/best/{model.safetensors,config.json}, RUN/splits.json and RUN/state.pt
#      (the resume state) into CKPT;
#   2. held-out evaluation (bench/results/heldout_drogon.json);
#   3. latent report (merged into bench/results/latent_heldout.json) and its figure;
#   4. the learning curve (bench/results/training_curve.json, docs/img/learning_curve.png);
#   5. inference latency (bench_inference_v2.json, and the inference / drogon bench rows);
#   6. the 200-episode closed-loop suite, DROGON's row with analytic frames, and the
#      confirmation seeds (the README's headline);
#   7. what is built on the suite's DROGON rows: suite seeds 1 to 4, both paired
#      comparisons, where the time goes (both hold-back files), the predictions inside the
#      loop, both planner sweeps, the DROGON video and DROGON's variant rows (the
#      resumable ones start afresh: their recorded settings hold the checkpoint's digest,
#      so a resume is refused); steps 6 and 7 are bench/refresh_closed_loop.sh with
#      WHAT=drogon;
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
if ! skip 6 || ! skip 7; then  # bench/refresh_closed_loop.sh, DROGON's rows only
  step "6-7" "the closed loop (bench/refresh_closed_loop.sh, WHAT=drogon)"
  loop_skip=""
  skip 6 && loop_skip="1 7"
  skip 7 && loop_skip="$loop_skip 2 4 5 6"
  WHAT=drogon SKIP="$loop_skip" bench/refresh_closed_loop.sh
fi
if ! skip 8; then
  step 8 "BEV gap"
  $PY bench/bev_gap.py --lidar data/bevgap_lidar --analytic data/bevgap_analytic --ckpt "$CKPT" \
    --json "$R/bev_gap.json"
fi
step 9 "docs"
$PY bench/make_docs.py
echo "refresh done ($(date -u +%H:%M:%S) UTC)"
