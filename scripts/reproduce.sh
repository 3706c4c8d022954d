#!/usr/bin/env bash
# Re-run a committed confirmation from scratch: its plan's cells in the plan's order, on its
# seeds, then every report and the plan's verdicts. Resumable: run it again after an
# interruption (finished runs are skipped, a killed one resumes from its last checkpoint).
#
#   scripts/reproduce.sh paper [--dry-run]     the paper preset (reports/paper/PLAN.md)
#   scripts/reproduce.sh strong [--dry-run]    the strong preset (reports/strong/PLAN.md)
#
# Environment: DB (default sqlite:///results/PRESET/PRESET.db), JOBS (default 2),
# SAFECLI (default .venv/bin/safecli, else safecli on PATH).
set -euo pipefail
cd "$(dirname "$0")/.."
preset="${1:-}"
dry="${2:-}"
case "$preset" in
  paper) algos="all" ;;
  strong) algos="dqn,two-dqn,joint-dqn" ;;
  *) echo "usage: scripts/reproduce.sh paper|strong [--dry-run]" >&2; exit 2 ;;
esac
if [ -n "$dry" ] && [ "$dry" != "--dry-run" ]; then
  echo "scripts/reproduce.sh: unknown option '$dry' (only --dry-run)" >&2; exit 2
fi
plan="reports/$preset/plan.toml"
if [ ! -f "$plan" ]; then
  echo "scripts/reproduce.sh: no committed plan $plan: the $preset preset has no confirmation to reproduce yet" >&2
  exit 2
fi
SAFECLI="${SAFECLI:-$( [ -x .venv/bin/safecli ] && echo .venv/bin/safecli || echo safecli )}"
JOBS="${JOBS:-2}"
if [ -z "${DB:-}" ]; then
  mkdir -p "results/$preset"
  DB="sqlite:///results/$preset/$preset.db"
fi
# The plan's seeds and its domains in order, read from the plan itself.
read -r seeds envs < <(python3 - "$plan" <<'EOF'
import sys, tomllib
plan = tomllib.load(open(sys.argv[1], "rb"))
seeds = plan["plan"]["seeds"]
seeds = seeds if isinstance(seeds, str) else ",".join(map(str, seeds))
envs = list(dict.fromkeys(c["env"] for c in plan.get("cells", []) if not any("@" in a for a in c["algos"])))
print(seeds, ",".join(envs))
EOF
)
sweep=$(grep -q '@0\.9' "$plan" && echo yes || echo no)
start=$(date +%s)
plans=$(mktemp)
trap 'rm -f "$plans"' EXIT
IFS=, read -ra domains <<< "$envs"
for env in "${domains[@]}"; do
  "$SAFECLI" run --env "$env" --algo "$algos" --preset "$preset" --seed "$seeds" \
    --jobs "$JOBS" --db "$DB" ${dry:+--dry-run} | tee -a "$plans"
done
if [ "$sweep" = yes ]; then
  "$SAFECLI" sweep-theta urban --preset "$preset" --seed "$seeds" --jobs "$JOBS" --db "$DB" \
    ${dry:+--dry-run} | tee -a "$plans"
fi
if [ -n "$dry" ]; then  # the commands run one after the other: their projections add up
  awk -v jobs="$JOBS" '/projected: ~/ { one += substr($2, 2) }
    /jobs in parallel: ~/ { par += substr($6, 2); seen = 1 }
    END { printf "the whole reproduction: ~%.0f min on one core", one
          if (seen) printf ", ~%.0f min with %d jobs", par, jobs
          print "" }' "$plans"
fi
if [ -z "$dry" ]; then
  out="results/$preset/reports"
  "$SAFECLI" report all --db "$DB" --out "$out"
  "$SAFECLI" report confirmation --plan "$plan" --db "$DB" --out "$out"
  echo "reproduction wall time: $(( $(date +%s) - start )) s" >&2
fi
