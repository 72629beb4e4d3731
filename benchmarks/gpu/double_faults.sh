# Trains and measures the two-joint policies of the "Two joints at once" issue on one GPU (the
# privileged observation and the main job's recipe). JOBS (default "universal") run concurrently;
# concurrent jobs slow each other.
#   universal  every fault of one or two joints (--fault random --random-max-joints 2, onsets in
#              [0, 5] s), a population of SEEDS learners (default 3: the median over seeds) to
#              TRAIN_TIME s (default 330) or its gait stop; then, for every learner's best policy, the
#              MJX double-fault matrix (216 pairs x 4 starts) and the 25-case single matrix (32 starts)
#   universal_big_buffer  the same with a replay buffer of 4 M transitions per learner (1 M holds the
#              last ~50 s of a learner's experience; on 2026-12-25 the pairs' success fell from a
#              peak of 88-94 % to 79-81 % by 354 s while the critic loss doubled: is it forgetting?)
#   pair specialists, SEEDS_PAIR learners each (default 1), for the feasibility of the hardest pairs
#   (a universal policy walks none of them: run of 2026-12-25): pair_front_knees (FR+FL knee free),
#   pair_rear_knees (RR+RL knee free), pair_right_knees (FR+RR knee free), pair_left_hips (FL+RL hip
#   free); both joints fail at onsets drawn in [0, 5] s; SPEED (default 0.2 m/s) is their target
#   speed; then their own scenario (eval.py --fault PAIR, both at 0.2 s as in seed-sim) over 32 starts
# EXTRA adds flags to every training run. Results: $OUT/<job>.tgz (the run dir without checkpoints
# and tb/, with the evals; <job>_policies.tgz: written before them), $OUT/log.txt (the logs' tails
# and the evals).
# CPU rehearsal: MJX_QUAD_TINY=1 OUT=/tmp/out JOBS="universal pair_front_knees" bash benchmarks/gpu/double_faults.sh
set -u
source benchmarks/gpu/job_dirs.sh
if [ -z "${MJX_QUAD_TINY:-}" ]; then
  source benchmarks/gpu/common.sh; S=""; EV=""; EVD=""
else
  export PYTHONUNBUFFERED=1; TRAIN_TIME=${TRAIN_TIME:-40}; SLACK=${SLACK:-900}  # CPU compiles
  BIG_BUFFER=1024; S="--num-envs 4 --batch-size 16 --updates-per-iter 2 --buffer-size 512 --warmup-steps 16 --episode-steps 20 --eval-episodes 1 --eval-every 15"
  EV="--episodes 1 --duration 0.5"; EVD="--episodes 1 --duration 0.5 --onset 0..0.2"
fi
JOBS=${JOBS:-universal}
export XLA_PYTHON_CLIENT_PREALLOCATE=false  # concurrent jobs: each takes what it needs
W=/tmp/double; rm -rf $W; mkdir -p $W $OUT
declare -A FAULT=([pair_front_knees]="FR_knee:free@0..5,FL_knee:free@0..5"
                  [pair_rear_knees]="RR_knee:free@0..5,RL_knee:free@0..5"
                  [pair_right_knees]="FR_knee:free@0..5,RR_knee:free@0..5"
                  [pair_left_hips]="FL_hip:free@0..5,RL_hip:free@0..5")
for job in $JOBS; do
  mkdir -p $W/$job
  if [ $job = universal ] || [ $job = universal_big_buffer ]; then
    ARGS="--fault random --random-max-joints 2 --random-onset 0..5 --population ${SEEDS:-3}"
    BB=""; [ $job = universal_big_buffer ] && BB="--buffer-size ${BIG_BUFFER:-4000000}"  # after $S: it wins
  elif [ -n "${FAULT[$job]:-}" ]; then
    ARGS="--fault ${FAULT[$job]} --target-speed ${SPEED:-0.2} --population ${SEEDS_PAIR:-1}"; BB=""
  else
    echo "unknown job $job (universal universal_big_buffer ${!FAULT[*]})" >&2; exit 2
  fi
  ( timeout $(( ${TRAIN_TIME:-330} + ${SLACK:-150} )) python train.py $ARGS --export-all --max-time ${TRAIN_TIME:-330} \
      $S $BB ${EXTRA:-} --compile-cache $W/cache_$job --out $W/$job/run > $W/$job/train.log 2>&1
    echo "train.py rc $?" >> $W/$job/train.log ) &
done
wait
for job in $JOBS; do  # the policies and logs first, so that an eval cut by the call's limit loses none
  tar czf $OUT/${job}_policies.tgz -C $W --exclude=checkpoints --exclude=tb --exclude=replay $job
done
for job in $JOBS; do
  R=$W/$job/run; T=$W/$job/evals.txt
  grep -E "robots on|first iteration|gait eval|stopped|=>|seed-|rank|learner|rc " $W/$job/train.log | tail -n 30 > $T
  for pol in $(job_policies $R); do
    [ -d "$pol" ] || continue
    m=$(job_member $pol); echo "== $job $m" >> $T
    EC="--compile-cache $W/cache_eval_$job"  # the learners share the shapes: one compile per job
    if [[ $job == universal* ]]; then
      python eval.py --policy $pol --double --onset 0..5 $EVD $EC --out $R/members/$m/eval/double >> $T 2>&1
      python eval.py --policy $pol --matrix --onset 0..5 $EVD $EC --out $R/members/$m/eval/matrix >> $T 2>&1
    else
      python eval.py --policy $pol --fault "${FAULT[$job]//@0..5/@0.2}" ${EV:---episodes 32} $EC \
        --out $R/members/$m/eval/pair >> $T 2>&1
    fi
  done
  pack_job $W $job $OUT
  cat $T
done > $OUT/log.txt 2>&1
