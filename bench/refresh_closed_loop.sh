#!/usr/bin/env bash
# Remake every closed-loop result of the prediction-aware planner, after a change of the
# planner's or the DROGON adapter's defaults (or of the shipped checkpoint).
#
#   nohup bench/refresh_closed_loop.sh > runs/refresh_closed_loop.log 2>&1 &
#
# WHAT=planner (the default): the planner changed, so every predictor's rows are run again:
#   1. the 200-episode suite (seed 0, every planner and predictor) and DROGON with
#      analytic frames;
#   2. suite seeds 1 to 6, Const-Vel and DROGON, and the three paired comparisons (five
#      seeds, the seeds no setting was picked on, the two fresh seeds 5 and 6);
#   3. the reference planners on three presets;
#   4. where the time goes (both hold-back files) and the predictions inside the loop
#      (also with lanes="through");
#   5. both planner sweeps and the DROGON video;
#   6. DROGON's variant rows on the suite (latent scale 1 with standing model / snap /
#      const-vel);
#   7. the confirmation seeds (bench/confirm_seeds.sh, the README's headline);
#   8. the generated docs (bench/make_docs.py).
# WHAT=drogon: only DROGON's predictions changed (bench/refresh_drogon.sh calls it so):
#   steps 2 and 7 rerun only DROGON's rows (--update), and step 3 is left out.
# About 3 hours on 2 idle cores (WHAT=drogon: about 130 minutes). SKIP="5 6" leaves out
# steps; SEEDS="3 4" reruns only those seeds in step 2 (the others' files already made, e.g. by a
# pick on the tuning seeds).
set -euo pipefail
cd "$(dirname "$0")/.."
WHAT=${WHAT:-planner}
SKIP=" ${SKIP:-} "
SEEDS=${SEEDS:-1 2 3 4 5 6}
PY=.venv/bin/python
DS=.venv/bin/drogon-sim
R=bench/results
case "$WHAT" in
  planner) SEED_PREDICTORS=const-vel,drogon; UPDATE=() ;;
  drogon) SEED_PREDICTORS=drogon; UPDATE=(--update) ;;
  *) echo "WHAT=$WHAT: expected planner or drogon" >&2; exit 2 ;;
esac
SUITE=(--scenarios urban-4way-signal,priority-4way --episodes 100 --workers 2 --samples 20
       --env-config '{"time_limit_s": 40}')

step() { echo "== step $1: $2 ($(date -u +%H:%M:%S) UTC)"; }
skip() { [[ "$SKIP" == *" $1 "* ]]; }

if ! skip 1; then
  step 1 "closed-loop suite (200 episodes per pair) and DROGON with analytic frames"
  $DS closed-loop --planner idm,prediction --predictor const-vel,oracle,drogon "${SUITE[@]}" \
    --seed 0 --by-scenario --plot docs/img/closed_loop_suite.png --json "$R/closed_loop_suite.json"
  $DS closed-loop --planner prediction --predictor drogon --frames analytic "${SUITE[@]}" \
    --seed 0 --by-scenario --json "$R/closed_loop_drogon_analytic.json"
fi
if ! skip 2; then
  step 2 "suite seeds $SEEDS ($SEED_PREDICTORS) and the paired comparisons"
  for s in $SEEDS; do
    $DS closed-loop --planner prediction --predictor "$SEED_PREDICTORS" "${SUITE[@]}" --seed "$s" \
      --json "$R/closed_loop_suite_seed$s.json" ${UPDATE[@]+"${UPDATE[@]}"}
  done
  $DS compare "$R/closed_loop_suite.json" "$R/closed_loop_suite_seed1.json" "$R/closed_loop_suite_seed2.json" \
    "$R/closed_loop_suite_seed3.json" "$R/closed_loop_suite_seed4.json" \
    --a prediction:const-vel --b prediction:drogon --by-scenario \
    --plot docs/img/closed_loop_paired.png --json "$R/closed_loop_paired.json"
  $DS compare "$R/closed_loop_suite.json" "$R/closed_loop_suite_seed3.json" "$R/closed_loop_suite_seed4.json" \
    --a prediction:const-vel --b prediction:drogon --json "$R/closed_loop_paired_held_out.json"
  $DS compare "$R/closed_loop_suite_seed5.json" "$R/closed_loop_suite_seed6.json" \
    --a prediction:const-vel --b prediction:drogon --json "$R/closed_loop_paired_fresh.json"
fi
if [ "$WHAT" = planner ] && ! skip 3; then
  step 3 "reference planners (three presets)"
  $DS closed-loop --planner idm,prediction --predictor const-vel,oracle \
    --scenarios urban-4way-signal,priority-4way,residential-4way-stop --episodes 100 \
    --workers 2 --env-config '{"time_limit_s": 40}' --by-scenario --json "$R/closed_loop_planners.json"
fi
if ! skip 4; then
  step 4 "hold-back and the predictions inside the loop"
  rm -f "$R/closed_loop_hold_back.json" "$R/closed_loop_hold_back_model.json"  # not resumed
  $PY bench/hold_back.py --scenarios urban-4way-signal,priority-4way --episodes 100 \
    --predictors const-vel,drogon --json "$R/closed_loop_hold_back.json"
  $PY bench/hold_back.py --scenarios urban-4way-signal,priority-4way --episodes 100 \
    --predictors const-vel,drogon --predictor-config '{"drogon": {"standing": "model"}}' \
    --json "$R/closed_loop_hold_back_model.json"
  $PY bench/in_loop_accuracy.py --scenarios urban-4way-signal,priority-4way --episodes 5 \
    --seed 0 --json "$R/in_loop_accuracy.json"
  $PY bench/in_loop_accuracy.py --scenarios urban-4way-signal,priority-4way --episodes 5 \
    --seed 0 --lanes through --json "$R/in_loop_accuracy_through.json"
fi
if ! skip 5; then
  step 5 "planner sweeps and the DROGON video"
  rm -f "$R/closed_loop_body_margin.json" "$R/closed_loop_risk_sweep.json"  # not resumed
  $PY bench/planner_sweep.py --grid body=boxes,discs --grid safety_margin_m=1.0,0.75,0.5 \
    --json "$R/closed_loop_body_margin.json"
  $PY bench/planner_sweep.py --grid max_risk=0.1,0.2,0.3 --json "$R/closed_loop_risk_sweep.json"
  $DS closed-loop --planner prediction --predictor drogon --scenarios urban-4way-signal \
    --episodes 1 --seed 0 --samples 20 --env-config '{"time_limit_s": 40}' --video docs/img/closed_loop
fi
if ! skip 6; then
  step 6 "DROGON's variant rows on the suite"
  for st in const-vel model snap; do
    f=$st
    [ "$st" = const-vel ] && f=latent1
    $DS closed-loop --planner prediction --predictor drogon "${SUITE[@]}" --seed 0 \
      --predictor-config "{\"drogon\": {\"standing\": \"$st\", \"latent_scale\": 1.0, \"lanes\": \"model\"}}" \
      --json "$R/closed_loop_drogon_$f.json"
  done
fi
if ! skip 7; then
  step 7 "the confirmation seeds"
  if [ "$WHAT" = drogon ]; then
    FORCE=1 PREDICTORS=drogon bench/confirm_seeds.sh
  else
    FORCE=1 bench/confirm_seeds.sh
  fi
fi
step 8 "docs"
$PY bench/make_docs.py
echo "refresh done ($(date -u +%H:%M:%S) UTC)"
