# Measures ours against Brax PPO, cold, at one seed (one device call: about 410 s with the wheels' install):
# `run.py --suite peers` at 2048 robots, 180 s each, 16 evals, from an emptied cache dir, so that
# `peer_seeds.py` can take ours / PPO within each run over the seeds of consecutive calls
# (docs/throughput.md). Extra run.py arguments (ours' XLA options, the yardstick's eval compile)
# follow the seed as they are, e.g.
#   SEED=2 bash benchmarks/gpu/peers_seed.sh --peer-eval-compile serial  (default on a GPU: parallel)
# METHODS (default "ours ppo"), ROW_TIMEOUT (default 560 s). Results: $OUT/peers_s<SEED>.{json,txt}
# and its tail on stdout; then, here: python benchmarks/peer_seeds.py <the calls' JSONs>.
# CPU rehearsal: MJX_QUAD_TINY=1 OUT=/tmp/out bash benchmarks/gpu/peers_seed.sh
set -u
SEED=${SEED:-1}
if [ -z "${MJX_QUAD_TINY:-}" ]; then
  source benchmarks/gpu/common.sh > /dev/null
  A="--peer-budget 180 --peer-evals 16"
else
  export PYTHONUNBUFFERED=1; A="--smoke"
fi
mkdir -p $OUT
rm -rf /tmp/peers_cache_s$SEED $OUT/peers_s$SEED.json  # cold: no compile of an earlier run
timeout ${ROW_TIMEOUT:-560} python benchmarks/run.py --suite peers --peer-methods ${METHODS:-ours ppo} $A \
  --seed $SEED --compile-cache /tmp/peers_cache_s$SEED "$@" \
  --json $OUT/peers_s$SEED.json > $OUT/peers_s$SEED.txt 2>&1 || echo "peers seed $SEED: rc $?"
grep -v "^WARNING" $OUT/peers_s$SEED.txt | tail -30
