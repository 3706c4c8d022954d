#!/bin/bash
# Runs the first line of results/cn/queue.txt (preset env algos seeds), removes it, repeats.
# Frozen code snapshot /tmp/cnsnap2. One training process at a time.
cd /tmp/cnsnap2
export PYTHONPATH=/tmp/cnsnap2 OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
Q=/work/wt/science-cn/results/cn/queue.txt
DB=sqlite:////work/wt/science-cn/results/cn/cn.db
CFG=/work/wt/science-cn/results/cn/exp1.toml
while pgrep -f "safecli run .*results/cn/cn.db" >/dev/null; do sleep 5; done
while [ -s $Q ]; do
  line=$(head -1 $Q); sed -i 1d $Q
  set -- $line
  echo "$(date -u +%T) start $line"
  /usr/bin/time -f "$(date -u +%T) $line %e s" /work/venv/bin/safecli run --preset $1 --env $2 --algo $3 --seed $(echo $4 | sed 's/,/ --seed /g') --db $DB --config $CFG -q
done
