#!/usr/bin/env bash
# Try a setting of the prediction-aware planner in the closed loop, the way every setting
# on these pages was tried: picked on tuning seeds against the default, then judged on the
# suite's own seeds against the stored suite files, both predictors, episode by episode.
#
#   NAME=chord CONFIG='{"agent_heading": "chord"}' SEEDS="11 12" \
#     nohup bench/pick_planner_setting.sh pick > runs/chord-pick.log 2>&1 &
#   NAME=chord CONFIG='{"agent_heading": "chord"}' SEEDS="0 1 2 3 4" \
#     nohup bench/pick_planner_setting.sh judge > runs/chord-judge.log 2>&1 &
#
# pick:  on each of SEEDS (tuning seeds: never the suite's 0-6), the 200-episode suite with
#        the default planner (A) and with CONFIG (B), Const-Vel and DROGON, then
#        bench/results/closed_loop_${NAME}_pick.json (DROGON) and ..._pick_cv.json
#        (Const-Vel): `drogon-sim compare` of A and B.
# judge: on each of SEEDS (the suite's: 0 reads closed_loop_suite.json, s > 0
#        closed_loop_suite_seed$s.json), the suite with CONFIG, then
#        bench/results/closed_loop_${NAME}_held_out.json and ..._held_out_cv.json (with
#        --by-seed) against the stored files; run it only after the pick.
# Runs go to runs/$NAME/ (RUNS=... elsewhere); a run whose JSON is there already is kept,
# so the same command goes on after an interruption. About 7 minutes per seed and arm on
# 2 idle cores (EPISODES=... per scenario, 100 by default). CONFIG is the planner's keyword
# arguments (`--planner-config`'s "prediction" entry); with SETTING_OF=drogon it is the
# DROGON adapter's instead (`--predictor-config`'s "drogon" entry), and only DROGON's arms
# are run and compared (the setting changes nothing for Const-Vel).
set -euo pipefail
cd "$(dirname "$0")/.."
STAGE=${1:-}
: "${NAME:?NAME=... names the setting (file names)}"
: "${CONFIG:?CONFIG=... the planner settings, a JSON object}"
: "${SEEDS:?SEEDS=... the suite seeds, e.g. \"11 12\"}"
[[ "$NAME" =~ ^[a-z0-9_]+$ ]] || { echo "NAME=$NAME: expected lower-case letters, digits, _" >&2; exit 2; }
DS=${DS:-.venv/bin/drogon-sim}
PY=${PY:-.venv/bin/python}
R=bench/results
RUNS=${RUNS:-runs/$NAME}
$PY - "$CONFIG" <<'PYEOF' || { echo "CONFIG=$CONFIG: expected a JSON object" >&2; exit 2; }
import json, sys
try:
    ok = isinstance(json.loads(sys.argv[1]), dict)
except ValueError:
    ok = False
sys.exit(0 if ok else 1)
PYEOF
case "${SETTING_OF:-planner}" in
  planner) SETTING=(--planner-config "{\"prediction\": $CONFIG}"); RUN_PREDICTORS=const-vel,drogon ;;
  drogon) SETTING=(--predictor-config "{\"drogon\": $CONFIG}"); RUN_PREDICTORS=drogon ;;
  *) echo "SETTING_OF=$SETTING_OF: expected planner or drogon" >&2; exit 2 ;;
esac
PREDICTORS=(drogon)  # compared, in this order
[ "$RUN_PREDICTORS" = drogon ] || PREDICTORS+=(const-vel)
SUITE=(--planner prediction --predictor "$RUN_PREDICTORS"
       --scenarios urban-4way-signal,priority-4way --episodes "${EPISODES:-100}" --workers 2
       --samples 20 --env-config '{"time_limit_s": 40}')
mkdir -p "$RUNS"

run() {  # run SEED FILE [ARGS...]: the suite on SEED into FILE, unless FILE is there
  local seed=$1 file=$2
  shift 2
  if [ -s "$file" ]; then
    echo "== kept $file"
    return
  fi
  echo "== seed $seed -> $file ($(date -u +%H:%M:%S) UTC)"
  $DS closed-loop "${SUITE[@]}" --seed "$seed" --json "$file" "$@"
}

arms() {  # comma-separated files of SEEDS for one arm
  local out=() s
  for s in $SEEDS; do out+=("$1$s.json"); done
  (IFS=,; echo "${out[*]}")
}

case "$STAGE" in
  pick)
    for s in $SEEDS; do
      case " 0 1 2 3 4 5 6 " in *" $s "*)
        echo "seed $s is one of the suite's (0-6): pick on tuning seeds" >&2; exit 2 ;;
      esac
    done
    for s in $SEEDS; do
      run "$s" "$RUNS/default-seed$s.json"
      run "$s" "$RUNS/$NAME-seed$s.json" "${SETTING[@]}"
    done
    A=()
    for s in $SEEDS; do A+=("$RUNS/default-seed$s.json"); done
    B=$(arms "$RUNS/$NAME-seed")
    for p in "${PREDICTORS[@]}"; do
      suffix=""
      [ "$p" = const-vel ] && suffix=_cv
      $DS compare "${A[@]}" --a "prediction:$p" --b "prediction:$p@$B" \
        --json "$R/closed_loop_${NAME}_pick$suffix.json" > /dev/null
      echo "wrote $R/closed_loop_${NAME}_pick$suffix.json"
    done
    ;;
  judge)
    stored=()
    for s in $SEEDS; do
      f="$R/closed_loop_suite_seed$s.json"
      [ "$s" = 0 ] && f="$R/closed_loop_suite.json"
      [ -s "$f" ] || { echo "no stored suite file $f for seed $s" >&2; exit 2; }
      stored+=("$f")
      run "$s" "$RUNS/held-seed$s.json" "${SETTING[@]}"
    done
    B=$(arms "$RUNS/held-seed")
    for p in "${PREDICTORS[@]}"; do
      suffix=""
      [ "$p" = const-vel ] && suffix=_cv
      $DS compare "${stored[@]}" --a "prediction:$p" --b "prediction:$p@$B" --by-seed \
        --json "$R/closed_loop_${NAME}_held_out$suffix.json" > /dev/null
      echo "wrote $R/closed_loop_${NAME}_held_out$suffix.json"
    done
    ;;
  *)
    echo "usage: NAME=... CONFIG=... SEEDS=... $0 pick|judge" >&2
    exit 2
    ;;
esac
echo "done ($(date -u +%H:%M:%S) UTC)"
