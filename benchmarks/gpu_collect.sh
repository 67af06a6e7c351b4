#!/usr/bin/env bash
# Wait until the campaign is done or SECONDS pass, then pack what exists into $OUT.
# usage: bash benchmarks/gpu_collect.sh SECONDS
C=/tmp/campaign
end=$((SECONDS + ${1:-60}))
while [ ! -e $C/DONE ] && [ $SECONDS -lt $end ]; do sleep 5; done
[ -e $C/DONE ] && echo "campaign DONE" || echo "campaign still running"
cd $C && tar czf $OUT/results.tar.gz --exclude=checkpoints --exclude=src --exclude=jax_cache \
  --exclude=tensorboard . 2>/dev/null
ls -la $OUT; nvidia-smi --query-gpu=utilization.gpu,memory.used --format=csv
echo "== log"; cat $C/log.txt; echo "== driver"; tail -n 5 $C/driver.log
for f in $C/train_*.log $C/bench*.log; do [ -e $f ] && { echo "== $f"; tail -n 6 $f; }; done
