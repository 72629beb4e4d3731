# Training jobs on one GPU in one device call (<= 10 min), then the eval of each job's best policy.
# JOBS (default "A U V G") run concurrently, each a population (learners vmapped in one jit) that
# stops at the gait stop (every learner's gait eval success >= 95 % on every case, twice in a row)
# or at TRAIN_TIME s; every learner's best policy is exported (--export-all). Concurrent processes
# slow each other down: a job's wall-clock here is an upper bound of a solo run's.
#   A  recipe sweep of the default (--preset fast), SWEEP (default: speed weight K1 {1, 5}) x 3
#      seeds, FR-knee free-swing (each learner is a specialist; RUN/policy is the best one), with
#      policy averaging (--actor-avg AVG, default 0.001; 0 = off): each eval also scores the online
#      actor, so averaged vs online is paired within every learner
#   B  FastTD3's shapes: critic 1024x1024, actor 512x512, batch 32768, 3 seeds
#   C  --preset seed (the paper's Table 1), 3 seeds
#   S  the README's main job (FR-knee specialist, default recipe), 3 seeds
#   L  the main job with bfloat16 matmuls (--compute-dtype bfloat16; params stay float32), 3 seeds:
#      with S in the same call, learning in both precisions side by side
#   (since 2026-12-22 the default recipe on a GPU trains the track reward with a 1-cm / 2-cm path
#   kernel, the sway term, the path error observed and no fault flags; A B S L P G train it)
#   T  the track reward with fault flags, the path error hidden, a 5-cm kernel in x and no sway
#      term, as job T was first run (then on top of the seed-reward default; the preset's 2-cm y
#      kernel now stays, as the command line cannot unset it), 3 seeds
#   P  the default's env (job P's, measured before it became the default), PSWEEP (default
#      "sway_weight=0,-5": without and with the sway penalty, 6 learners) x 3 seeds
#   U  one policy for every single-joint fault, fault flags observed, onsets in [0, 5] s, 3 seeds,
#      on the seed reward with K1 = 5 (the GPU default when U-W were measured: `uni`)
#   V  U with balanced sampling (--fault-balance 0.5) and the curriculum (--curriculum 1), 3 seeds
#   H  U without fault flags (observation history H = 4 instead), 3 seeds
#   W  U with fault flags AND the history H = 4 (is the history why H learned faster than U?), 3 seeds
#   G  the FR-knee specialist on the vendored Unitree Go2 (--robot go2), 2 seeds
# BENCH=1 first runs the throughput rows solo (ceiling/env/rollout/training + profile at
# BENCH_ENVS robots, default "2048 8192", BENCH_TIME s at most, default 150) into $OUT/bench.json
# (the table in $OUT/bench.txt row by row); TRAIN_TIME is then cut by BENCH_TIME to fit one call.
# SOLO=1 then runs `python train.py --num-envs 2048` alone (F, SOLO_TIME s); LEARNER=1 the TD3
# update ceiling (45 s). Evals: specialists (A B C S L T P F G) on seed-sim / seed-onset and the matrix,
# U, V, H and W on the matrix with onsets drawn in [0, 5] s (MJX; U also native MuJoCo and the
# double-fault matrix, eval.py --double). MATRIX=0 skips the specialists' matrix (evaluate it on the CPU).
# Results: $OUT/log.txt, $OUT/sweep_<X>.json, $OUT/runs.tgz (run dirs without tb/ and checkpoints).
# CPU rehearsal: MJX_QUAD_TINY=1 OUT=/tmp/out JOBS="A U" bash benchmarks/gpu/train_and_eval.sh
set -u
JOBS=${JOBS:-A U V G}
if [ -z "${MJX_QUAD_TINY:-}" ]; then
  source benchmarks/gpu/common.sh
  export XLA_PYTHON_CLIENT_PREALLOCATE=false
  N=2048; T=${TRAIN_TIME:-360}; TF=${SOLO_TIME:-150}; S=""; R=/tmp/R; E=32; NE=8; K=1; ON=0..5
else
  export PYTHONUNBUFFERED=1
  N=4; T=90; TF=60; R=/tmp/R_tiny; E=2; NE=1; K=0; ON=0..0.4  # tiny episodes last 0.5 s
  S="--batch-size 16 --updates-per-iter 2 --buffer-size 512 --warmup-steps 16 --episode-steps 20 --eval-episodes 1"
fi
[ "${BENCH:-0}" = 1 ] && [ "$K" = 1 ] && T=$((T - ${BENCH_TIME:-150}))  # one call holds both
common="--num-envs $N --max-time $T --eval-every 20 --log-every 30 --checkpoint-every 1e9 --export-all --final-eval 0 ${EXTRA:-}"
big() { [ "$K" = 1 ] && echo "$@"; }
uni="--fault random --random-onset 0,5 --reward seed --observe-path 0 --observe-fault 1"
job() {
  case $1 in
    A) echo --sweep "${SWEEP:-speed_weight=1,5}" --seeds 3 --actor-avg ${AVG:-0.001} ;;
    B) echo $(big --critic-hidden 1024,1024 --actor-hidden 512,512 --batch-size 32768) --population 3 ;;
    C) echo --preset seed $(big --updates-per-iter 16) --population 3 ;;
    S) echo --population 3 ;;
    L) echo --compute-dtype bfloat16 --population 3 ;;
    T) echo --reward track --observe-path 0 --observe-fault 1 --track-sigma 0.05 --sway-weight 0 --population 3 ;;
    P) echo --sweep "${PSWEEP:-sway_weight=0,-5}" --seeds 3 ;;
    U) echo $uni $(big --eval-episodes 4) --population 3 ;;
    V) echo $uni --fault-balance 0.5 --curriculum 1 $(big --eval-episodes 4) --population 3 ;;
    H) echo $uni --observe-fault 0 --history 4 $(big --eval-episodes 4) --population 3 ;;
    W) echo $uni --history 4 $(big --eval-episodes 4) --population 3 ;;
    G) echo --robot go2 --population 2 ;;
    *) echo "unknown job $1" >&2; return 1 ;;
  esac
}
for x in $JOBS; do job $x > /dev/null || exit 2; done
[ -n "$(echo $JOBS)" ] || { echo "JOBS is empty"; exit 2; }
rm -rf $R; mkdir -p $R $OUT
if [ "${BENCH:-0}" = 1 ]; then  # solo on the GPU, before the training jobs take it
  if [ "$K" = 1 ]; then be="--num-envs ${BENCH_ENVS:-2048 8192} --repeats 3 --profile"; else be="--num-envs 4 --repeats 1"; fi
  PYTHONUNBUFFERED=1 timeout ${BENCH_TIME:-150} python benchmarks/run.py --suite throughput $be --json $OUT/bench.json > $OUT/bench.txt 2>&1
  echo "bench rc $?" >> $OUT/bench.txt
fi
report() {  # what has been measured so far, under $OUT (a call cut at its limit still returns it)
  for x in $JOBS F; do cp $R/$x/sweep.json $OUT/sweep_$x.json 2>/dev/null; done  # F: the SOLO run
  python benchmarks/gpu/summarize_runs.py $R > $OUT/log.txt 2>&1
  tail -n 8 $R/eval_*.log >> $OUT/log.txt 2>/dev/null
  cat $R/learner.txt >> $OUT/log.txt 2>/dev/null
  tar czf $OUT/runs.tgz --exclude tb --exclude checkpoints -C $R .
}
pids=""
for x in $JOBS; do
  # word splitting of $(job) is wanted, except inside the quoted sweep spec
  eval python train.py $common $S $(job $x | sed 's/--sweep \(.*\) --seeds/--sweep "\1" --seeds/') --out $R/$x > $R/$x.log 2>&1 &
  pids="$pids $!"
done
rm -f $R/.trained
(n=0; while [ ! -e $R/.trained ]; do sleep 5; n=$((n + 1)); [ $((n % 12)) = 0 ] && report; done) > /dev/null 2>&1 &
reporter=$!
wait $pids
touch $R/.trained; wait $reporter  # the reporter ends after its current report: no two at once
report
if [ "${SOLO:-0}" = 1 ]; then
  python train.py --num-envs $N --max-time $TF --eval-every 10 --log-every 20 $S --out $R/F > $R/F.log 2>&1
fi
# the evals of one job run one after another, the jobs' evals side by side
ev() { timeout ${2:-90} python eval.py --quiet --policy $R/${1%_*}/policy "${@:3}" >> $R/eval_$1.log 2>&1 || echo "eval $1 ${*:3}: rc $?" >> $R/eval_$1.log; }
for x in A B C S L T P F G; do
  [ -d $R/$x/policy ] || continue
  (ev $x 60 --scenario seed-sim --out $R/$x/eval/seed-sim
   ev $x 60 --scenario seed-onset --out $R/$x/eval/seed-onset
   [ "${MATRIX:-1}" = 1 ] && ev $x 70 --matrix --episodes $E --out $R/$x/eval/matrix) &
done
[ -d $R/U/policy ] && ev U 100 --matrix --episodes $NE --onset $ON --backend mujoco --out $R/U/eval/matrix_native &
[ -d $R/U/policy ] && ev U 100 --matrix --episodes $E --onset $ON --out $R/U/eval/matrix &
[ -d $R/U/policy ] && ev U_double 70 --double --episodes $((E / 8 + 1)) --onset $ON --out $R/U/eval/double &
[ -d $R/V/policy ] && ev V 100 --matrix --episodes $E --onset $ON --out $R/V/eval/matrix &
[ -d $R/H/policy ] && ev H 100 --matrix --episodes $E --onset $ON --out $R/H/eval/matrix &
[ -d $R/W/policy ] && ev W 100 --matrix --episodes $E --onset $ON --out $R/W/eval/matrix &
wait
if [ "$K" = 1 ] && [ "${LEARNER:-0}" = 1 ]; then  # the learner's ceiling, whatever fits in 45 s
  timeout 45 python benchmarks/learner.py --batch 32768 --width 1024 512 --json $OUT/learner.json > $R/learner.txt 2>&1
fi
report
cat $OUT/log.txt
nvidia-smi --query-gpu=name --format=csv,noheader 2>/dev/null
ls -la $OUT
