#!/usr/bin/env bash
# The strong preset's equal tuning budget: `safecli tune` with the same trials, the same
# design seeds and the same objective for every method it is run for, one domain after the
# other. The objective is safe-return: the best mean return among trials whose mean unsafe
# rate is at most the domain's goal level (Sub Hunt 0.1 %, elsewhere 1 %), else the least
# unsafe trial. Each domain's best trial is written as an experiments.toml fragment (and the whole
# study as JSON) beside the trials' database, ready to paste into the strong preset before
# its confirmation plan is committed (docs/TUNING.md). Resumable: a finished trial is not
# trained again (every trial is an ordinary run of the database; the study is kept in
# Optuna's storage in the database's results folder).
#
#   scripts/tune_strong.sh ALGO [ENV ...] [--dry-run]     e.g. scripts/tune_strong.sh dqn
#
# Environment: TRIALS (default 20), SEEDS (the design seeds, default 0-4), SPACE (default
# shared), OUT (default results/strong-tuning), JOBS (default 2: trials trained at a time),
# SAFECLI (default .venv/bin/safecli, else safecli on PATH).
set -euo pipefail
cd "$(dirname "$0")/.."
algo="${1:-}"
[ -n "$algo" ] || { echo "usage: scripts/tune_strong.sh ALGO [ENV ...] [--dry-run]" >&2; exit 2; }
shift
dry=""
envs=()
for arg in "$@"; do
  case "$arg" in
    --dry-run) dry=yes ;;
    -*) echo "scripts/tune_strong.sh: unknown option '$arg' (only --dry-run)" >&2; exit 2 ;;
    *) envs+=("$arg") ;;
  esac
done
[ ${#envs[@]} -gt 0 ] || envs=(continuum subhunt navigation urban)
SAFECLI="${SAFECLI:-$( [ -x .venv/bin/safecli ] && echo .venv/bin/safecli || echo safecli )}"
TRIALS="${TRIALS:-20}"
SEEDS="${SEEDS:-0-4}"
SPACE="${SPACE:-shared}"
JOBS="${JOBS:-2}"
OUT="${OUT:-results/strong-tuning}"

if [ -n "$dry" ]; then
  scratch=$(mktemp -d)
  trap 'rm -rf "$scratch"' EXIT
  # One trial is one run of the cell on the design seeds: its projection times the trials.
  total=0
  for env in "${envs[@]}"; do
    one=$("$SAFECLI" run --env "$env" --algo "$algo" --preset strong --seed "$SEEDS" \
      --dry-run --db "sqlite:///$scratch/plan.db" | awk '/projected: ~/ { print substr($2, 2) }')
    echo "$env/$algo: one trial ~$one min on one core; $TRIALS trials ~$(awk -v a="$one" -v t="$TRIALS" 'BEGIN { printf "%.0f", a * t }') min"
    total=$(awk -v a="$total" -v b="$one" -v t="$TRIALS" 'BEGIN { print a + b * t }')
  done
  awk -v t="$total" -v j="$JOBS" 'BEGIN { printf "the whole search: ~%.0f min on one core, ~%.0f min with %d trials at a time\n", t, t / j, j }'
  exit 0
fi

mkdir -p "$OUT"
DB="sqlite:///$OUT/tune.db"
for env in "${envs[@]}"; do
  case "$env" in subhunt) max_unsafe=0.1 ;; *) max_unsafe=1 ;; esac
  "$SAFECLI" tune "$env" --algo "$algo" --space "$SPACE" --trials "$TRIALS" --seeds "$SEEDS" \
    --objective safe-return --max-unsafe "$max_unsafe" --preset strong --jobs "$JOBS" --db "$DB" -q --json > "$OUT/.$algo-$env.json"
  mv "$OUT/.$algo-$env.json" "$OUT/$algo-$env.json"  # only a finished study's JSON
  python3 - "$OUT/$algo-$env.json" > "$OUT/.$algo-$env.toml" <<'EOF'
import json, sys
fragment = json.load(open(sys.argv[1]))["fragment"]
if fragment is None:
    sys.exit(f"{sys.argv[1]}: no finished trial, so no fragment")
print(fragment)
EOF
  mv "$OUT/.$algo-$env.toml" "$OUT/$algo-$env.toml"
  echo "$env/$algo: $OUT/$algo-$env.toml" >&2
done
