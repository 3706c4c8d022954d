#!/usr/bin/env bash
# The reference reproduction: the paper preset on every domain, the θ sweep of
# Figure 7, then every report. Resumable: run it again after an interruption.
#   scripts/reproduce.sh [DB_URL]     (default: sqlite:///results/paper/paper.db)
set -euo pipefail
cd "$(dirname "$0")/.."
SAFECLI="${SAFECLI:-.venv/bin/safecli}"
DB="${1:-sqlite:///results/paper/paper.db}"
JOBS="${JOBS:-2}"
start=$(date +%s)
"$SAFECLI" run --env subhunt,continuum,navigation,urban --algo dqn,two-dqn,joint-dqn,vi-dqn \
  --preset paper --jobs "$JOBS" --db "$DB"
"$SAFECLI" sweep-theta urban --preset paper --jobs "$JOBS" --db "$DB"
"$SAFECLI" report all --db "$DB" --out reports
echo "reproduction wall time: $(( $(date +%s) - start )) s" >&2
