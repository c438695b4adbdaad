#!/usr/bin/env bash
# The confirmation seeds: every planner and predictor of the suite on suite seeds that no
# setting was ever picked or judged on, for the README's headline.
#
#   nohup bench/confirm_seeds.sh > runs/confirm_seeds.log 2>&1 &
#
# On each of SEEDS (20 to 24 by default) the 200-episode suite with the blind IDM planner
# and the prediction-aware planner with Const-Vel, Oracle and DROGON
# (bench/results/closed_loop_confirm_seed$s.json); then DROGON against Const-Vel episode by
# episode (closed_loop_confirm_paired.json) and the picture of the pooled episodes
# (docs/img/closed_loop_confirm.png). A seed whose file is there already is kept (the same
# command goes on after an interruption); FORCE=1 runs it again. PREDICTORS=drogon with
# FORCE=1 reruns only DROGON's rows (--update), after a change to DROGON alone. About 11
# minutes per seed on 2 idle cores.
#
# Never pick or judge a setting on these seeds: they are the one sample of episodes that
# no choice of this project has seen.
set -euo pipefail
cd "$(dirname "$0")/.."
SEEDS=${SEEDS:-20 21 22 23 24}
PREDICTORS=${PREDICTORS:-const-vel,oracle,drogon}
FORCE=${FORCE:-0}
PY=${PY:-.venv/bin/python}
DS=${DS:-.venv/bin/drogon-sim}
R=bench/results
SUITE=(--scenarios urban-4way-signal,priority-4way --episodes "${EPISODES:-100}" --workers 2
       --samples 20 --env-config '{"time_limit_s": 40}')
case "$PREDICTORS" in
  const-vel,oracle,drogon) PLANNERS=idm,prediction; UPDATE=() ;;
  *) PLANNERS=prediction; UPDATE=(--update) ;;
esac

for s in $SEEDS; do
  case " 0 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16 " in *" $s "*)
    echo "seed $s has been tuned or judged on: confirmation seeds are 20 and above" >&2; exit 2 ;;
  esac
done
files=()
for s in $SEEDS; do
  f="$R/closed_loop_confirm_seed$s.json"
  files+=("$f")
  if [ -s "$f" ] && [ "$FORCE" != 1 ]; then
    echo "== kept $f"
    continue
  fi
  upd=()
  [ -s "$f" ] && upd=(${UPDATE[@]+"${UPDATE[@]}"})  # a missing file is run whole
  echo "== seed $s -> $f ($(date -u +%H:%M:%S) UTC)"
  $DS closed-loop --planner "$PLANNERS" --predictor "$PREDICTORS" "${SUITE[@]}" --seed "$s" \
    --json "$f" ${upd[@]+"${upd[@]}"}
done
$DS compare "${files[@]}" --a prediction:const-vel --b prediction:drogon --by-seed \
  --json "$R/closed_loop_confirm_paired.json" > /dev/null
echo "wrote $R/closed_loop_confirm_paired.json"
$PY bench/plot_suites.py "${files[@]}" --pool --out docs/img/closed_loop_confirm.png \
  --title "confirmation seeds ${SEEDS// /, }: $(( ${#files[@]} * ${EPISODES:-100} * 2 )) episodes per row"
echo "done ($(date -u +%H:%M:%S) UTC)"
