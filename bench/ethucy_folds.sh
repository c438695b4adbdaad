#!/usr/bin/env bash
# DROGON-E on the five ETH/UCY leave-one-out folds, one after another, then the table and figure.
#
#   nohup flock runs/cpu.lock bench/ethucy_folds.sh > runs/ethucy_folds.log 2>&1 &
#
# Resumable: run it again after an interruption; a finished fold (RUNS/SCENE/.done) is
# skipped and an interrupted one resumes from its state.pt. Environment:
#   DATA     ETH/UCY datasets folder   (default ../shared/data/ethucy/datasets)
#   RUNS     run folder, one sub-folder per left-out scene (default runs/ethucy)
#   STEPS    optimiser steps per fold  (default: ETHUCY_FOLD_OVERRIDES, 900)
#   THREADS  torch CPU threads         (default 2)
#   RESULTS  table stem                (default bench/results/ethucy_drogon_e -> .json, .md)
#   FIGURE   samples figure            (default docs/img/ethucy_samples.png)
#   INIT_FROM start every fold from these weights (e.g. DROGON-E pretrained on synthetic
#            pedestrians, docs/real_data.md); default: from scratch
#   GOAL_TEMPERATURE  Prob-20's goal temperature for the evaluation (default 1, the
#            paper's; bench/sampling_sweep.py picks one on the validation splits)
#   LATENT_SCALE  Prob-20's z spread for the evaluation (default 1, the paper's; picked
#            by bench/sampling_sweep.py with the goal temperature)
# Writes RUNS/<scene>/ (checkpoints, logs), RESULTS.{json,md} and FIGURE.
set -euo pipefail
cd "$(dirname "$0")/.."
DATA=${DATA:-../shared/data/ethucy/datasets}
RUNS=${RUNS:-runs/ethucy}
THREADS=${THREADS:-2}
RESULTS=${RESULTS:-bench/results/ethucy_drogon_e}
FIGURE=${FIGURE:-docs/img/ethucy_samples.png}
STEPS_SET=()
if [ -n "${STEPS:-}" ]; then STEPS_SET=(--set "max_steps=$STEPS"); fi
INIT_SET=()
if [ -n "${INIT_FROM:-}" ]; then INIT_SET=(--init-from "$INIT_FROM"); fi
mkdir -p "$RUNS" "$(dirname "$RESULTS")" "$(dirname "$FIGURE")"
echo "ethucy folds start $(date -u)"
for scene in eth hotel univ zara1 zara2; do
  if [ -f "$RUNS/$scene/.done" ]; then
    echo "$scene: done before, skipped"
    continue
  fi
  t0=$(date +%s)
  .venv/bin/drogon-sim train --data "ethucy:$DATA" --scene "$scene" --variant drogon-e \
    --out "$RUNS/$scene" --threads "$THREADS" --no-progress "${STEPS_SET[@]}" "${INIT_SET[@]}" \
    > "$RUNS/train_$scene.log" 2>&1
  touch "$RUNS/$scene/.done"
  echo "$scene: trained in $(( $(date +%s) - t0 )) s, ending $(date -u +%H:%M:%S) UTC" \
    | tee -a "$RUNS/times.txt"
done
t0=$(date +%s)
.venv/bin/drogon-sim evaluate --data "ethucy:$DATA" --ckpt "$RUNS" --threads "$THREADS" \
  --goal-temperature "${GOAL_TEMPERATURE:-1}" --latent-scale "${LATENT_SCALE:-1}" --json "$RESULTS.json" > "$RUNS/eval.txt" 2> "$RUNS/eval.err"
{
  echo "# DROGON-E on ETH/UCY (leave-one-out, obs 8 / pred 12 at 0.4 s)"
  echo
  echo "Best-of-20 minADE / minFDE per pedestrian (m); one checkpoint per fold"
  echo "(\`bench/ethucy_folds.sh\`, $(date -u +%Y-%m-%d)${INIT_FROM:+, every fold started from $INIT_FROM}${GOAL_TEMPERATURE:+, goal temperature $GOAL_TEMPERATURE}${LATENT_SCALE:+, latent scale $LATENT_SCALE})."
  echo
  echo '```'
  grep -v '^wrote ' "$RUNS/eval.txt"
  echo '```'
  echo
  echo "Training (THREADS=$THREADS, $(nproc) cores):"
  echo
  sed 's/^/- /' "$RUNS/times.txt" 2>/dev/null || true
} > "$RESULTS.md"
cat "$RUNS/eval.txt"
echo "evaluated in $(( $(date +%s) - t0 )) s" | tee -a "$RUNS/times.txt"
.venv/bin/python bench/ethucy_figure.py --data "$DATA" --ckpt "$RUNS" --out "$FIGURE" \
  --goal-temperature "${GOAL_TEMPERATURE:-1}" --latent-scale "${LATENT_SCALE:-1}"
echo "ethucy folds end $(date -u)"
