# The learning-recipe sweep (one device call, ~9 min): four training processes share the GPU,
# each a population (learners vmapped in one jit) of one network/batch shape; each stops when
# every learner reached the gait (gait eval success >= 95 % on faulty and healthy robots, twice
# in a row) or at --max-time.
#   A  the default recipe (--preset fast: critic 512x512, batch 16384, 32 updates / 8 env steps =
#      32 samples per collected transition), tau {0.01, 0.05} x speed weight K1 {1, 5} x 3 seeds
#   B  critic 1024x1024, actor 512x512, batch 32768, 32 updates (64 samples/transition), 3 seeds
#   C  --preset seed (the paper's Table 1: OU noise, tau 0.001, no fall penalty), 3 seeds
#   D  --fault random (one policy for every single-joint fault), default recipe, 2 seeds
# Concurrent processes slow each other down: wall-clock here is an upper bound of a solo run's.
# Then F: the README's main job alone on the GPU, `python train.py --num-envs 2048` (default recipe,
# seed 0), capped at 160 s, with its final seed-sim / seed-onset eval.
# Results: $OUT/sweep_<X>.json, $OUT/runs.tgz (run dirs without tb/ and checkpoints), $OUT/log.txt.
# CPU rehearsal: MJX_QUAD_TINY=1 OUT=/tmp/out bash benchmarks/gpu/recipe_sweep.sh
set -u
if [ -z "${MJX_QUAD_TINY:-}" ]; then
  source benchmarks/gpu/common.sh
  export XLA_PYTHON_CLIENT_PREALLOCATE=false
  N=2048; T=${SWEEP_TIME:-260}; TF=${SOLO_TIME:-160}; S=""; R=/tmp/R
else
  export PYTHONUNBUFFERED=1
  N=4; T=100; TF=60; R=/tmp/R_tiny
  S="--batch-size 16 --updates-per-iter 2 --buffer-size 512 --warmup-steps 16 --episode-steps 20 --eval-episodes 1"
fi
rm -rf $R; mkdir -p $R
common="--num-envs $N --max-time $T --eval-every 15 --log-every 30 --checkpoint-every 1e9 --export-all --final-eval 0"
big() { [ -z "${MJX_QUAD_TINY:-}" ] && echo "$@"; }
python train.py $common $S --sweep "tau=0.01,0.05;speed_weight=1,5" --seeds 3 --out $R/A > $R/A.log 2>&1 &
python train.py $common $(big --critic-hidden 1024,1024 --actor-hidden 512,512 --batch-size 32768) $S \
  --population 3 --out $R/B > $R/B.log 2>&1 &
python train.py $common --preset seed $(big --updates-per-iter 16) $S --population 3 --out $R/C > $R/C.log 2>&1 &
python train.py $common $S --fault random $(big --eval-episodes 8) --population 2 --out $R/D > $R/D.log 2>&1 &
wait
python train.py --num-envs $N --max-time $TF --eval-every 10 --log-every 20 $S --out $R/F > $R/F.log 2>&1
if [ -z "${MJX_QUAD_TINY:-}" ] && [ "${LEARNER:-1}" = 1 ]; then  # the learner's ceiling (issue 11), whatever fits in 45 s
  timeout 45 python benchmarks/learner.py --batch 32768 --width 1024 512 --json $OUT/learner.json > $R/learner.txt 2>&1
fi
for x in A B C D F; do
  echo "=== $x"; grep -v "^\[" $R/$x.log | tail -22; grep "gait eval" $R/$x.log | tail -3
  cp $R/$x/sweep.json $OUT/sweep_$x.json 2>/dev/null
done > $OUT/log.txt
cat $R/learner.txt >> $OUT/log.txt 2>/dev/null
cat $OUT/log.txt
nvidia-smi --query-gpu=name --format=csv,noheader 2>/dev/null
tar czf $OUT/runs.tgz --exclude tb --exclude checkpoints -C $R .
ls -la $OUT
