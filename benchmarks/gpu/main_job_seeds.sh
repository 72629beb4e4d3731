# The README's main job on the GPU, three seeds at once (~5 min): `python train.py --num-envs 2048`
# with the default recipe as a population of 3 learners (seeds 0, 1, 2; 3 x 2048 robots in one jit),
# stopping when all three reached the gait or at $T s. Each learner shares the GPU with two others,
# so its time to gait is an upper bound of a solo run's. Results: $OUT/F3.tgz (run dir without tb/
# and checkpoints, with every learner's best policy), $OUT/log.txt.
# CPU rehearsal: MJX_QUAD_TINY=1 OUT=/tmp/out bash benchmarks/gpu/main_job_seeds.sh
set -u
if [ -z "${MJX_QUAD_TINY:-}" ]; then
  source benchmarks/gpu/common.sh
  N=2048; T=${RUN_TIME:-200}; S=""; R=/tmp/F3
else
  export PYTHONUNBUFFERED=1
  N=4; T=60; R=/tmp/F3_tiny
  S="--batch-size 16 --updates-per-iter 2 --buffer-size 512 --warmup-steps 16 --episode-steps 20 --eval-episodes 1"
fi
rm -rf $R
python train.py --num-envs $N --population 3 --export-all --max-time $T --eval-every 10 --log-every 20 \
  --checkpoint-every 1e9 $S --out $R > /tmp/F3.log 2>&1
cp /tmp/F3.log $R/train.log
grep -v "^\[.*steps" /tmp/F3.log | tail -40 > $OUT/log.txt
cat $OUT/log.txt
tar czf $OUT/F3.tgz --exclude tb --exclude checkpoints -C $(dirname $R) $(basename $R)
ls -la $OUT
