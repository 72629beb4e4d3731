# Throughput rows in one device call: the throughput suite (ceiling, ceiling_hold,
# env, rollout, training) on our robot at OURS_ENVS robots (default "2048 8192") and on the vendored
# Go2 at GO2_ENVS (default "2048"), each suite under its own timeout (OURS_TIME / GO2_TIME s,
# default 240 / 150) so a slow row cannot take the other robot's rows with it.
# Results: $OUT/ours.json, $OUT/go2.json, the tables in $OUT/ours.txt, $OUT/go2.txt.
# CPU rehearsal: MJX_QUAD_TINY=1 OUT=/tmp/out bash benchmarks/gpu/throughput_rows.sh
set -u
if [ -z "${MJX_QUAD_TINY:-}" ]; then
  source benchmarks/gpu/common.sh; rep="--repeats 2"
else
  export PYTHONUNBUFFERED=1; OURS_ENVS=${OURS_ENVS:-4}; GO2_ENVS=${GO2_ENVS:-4}; rep="--repeats 1"
fi
mkdir -p $OUT
timeout ${OURS_TIME:-240} python benchmarks/run.py --suite throughput --num-envs ${OURS_ENVS:-2048 8192} $rep \
  --json $OUT/ours.json > $OUT/ours.txt 2>&1; echo "ours rc $?" >> $OUT/ours.txt
timeout ${GO2_TIME:-150} python benchmarks/run.py --suite throughput --robot go2 --num-envs ${GO2_ENVS:-2048} $rep \
  --json $OUT/go2.json > $OUT/go2.txt 2>&1; echo "go2 rc $?" >> $OUT/go2.txt
cat $OUT/ours.txt $OUT/go2.txt
