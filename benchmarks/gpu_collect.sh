#!/usr/bin/env bash
# Wait until the campaign is done or SECONDS pass, then pack what exists into $OUT. It also
# packs every PACK_S seconds (default 60) while waiting: a call cut at the lease's last second
# still brings back the newest export. STOP_AFTER=N: after N seconds send SIGTERM to the training
# runs, which then save and export at the end of their chunk in flight (catwalk_jax.train), so
# the last call of a lease, knowing the time left, ends them on time. Files over 16 MiB do not
# come back from a device call, so only each run's newest learner/ step is packed (each is ~5 MB;
# three were kept), and tar's exit 1 (a log grew while it read) still counts as packed.
# usage: [STOP_AFTER=N] [PACK_S=N] bash benchmarks/gpu_collect.sh SECONDS
C=${CAMPAIGN_DIR:-/tmp/campaign}  # CAMPAIGN_DIR: for tests
pack() {  # into a temporary name first: a call killed mid-pack keeps the previous archive
  local ex=() d
  for d in $C/runs/*/learner; do  # the newest learner step only: each is ~5 MB
    [ -d $d ] && for s in $(ls $d | grep -E '^[0-9]+$' | sort -n | head -n -1); do
      ex+=(--exclude=./runs/$(basename $(dirname $d))/learner/$s); done
  done
  (cd $C && tar czf $OUT/.results.tar.gz --exclude=checkpoints --exclude=src \
    --exclude=jax_cache --exclude=tensorboard "${ex[@]}" . 2>/dev/null; [ $? -le 1 ]) && \
    mv $OUT/.results.tar.gz $OUT/results.tar.gz
}
end=$((SECONDS + ${1:-60}))
next_pack=$((SECONDS + ${PACK_S:-60}))
stop_at=$((SECONDS + ${STOP_AFTER:-999999}))
while [ ! -e $C/DONE ] && [ $SECONDS -lt $end ]; do
  sleep 5
  if [ $SECONDS -ge $stop_at ]; then
    echo "[$(date +%T)] SIGTERM to the training runs"; pkill -TERM -f '^python3 -m catwalk_jax.train'
    stop_at=999999
  fi
  [ $SECONDS -ge $next_pack ] && { pack; next_pack=$((SECONDS + ${PACK_S:-60})); }
done
[ -e $C/DONE ] && echo "campaign DONE" || echo "campaign still running"
pack
ls -la $OUT; nvidia-smi --query-gpu=utilization.gpu,memory.used --format=csv
echo "== log"; cat $C/log.txt; echo "== driver"; tail -n 5 $C/driver.log
for f in $C/train_*.log $C/bench*.log; do [ -e $f ] && { echo "== $f"; tail -n 6 $f; }; done
