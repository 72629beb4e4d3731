# Trains the policies of the "Ready for a real robot" issue on one GPU and evaluates them in MJX:
# the onboard observation (no world position, velocity or height) under the default domain
# randomization (`--preset onboard`). JOBS (default "specialist all_fault") run concurrently, each
# a population of SEEDS learners in one jit (default 3: the median over seeds) capped at
# TRAIN_TIME s (default 420) and stopped earlier by the gait stop; every learner's best policy is
# exported (--export-all). Concurrent jobs slow each other: a job's wall-clock here bounds a solo
# run's from above.
#   specialist  FR-knee free swing, onsets in [0, 12] s (the preset's fault)
#   all_fault   every single-joint fault (--fault random, onsets in [0, 5] s)
#   go2         all_fault on the vendored Unitree Go2 (--robot go2)
#   all_fault_nodr  all_fault without domain randomization (--dr none): is the DR what keeps the
#               onboard all-fault policy from its faults (run 12: 53 % no fall native at 380 s)?
#   ablations of the specialist (which part makes it hard): onboard_nodr (no domain randomization),
#   privileged_dr (the privileged observation under it), body_vel (with the estimator's velocity);
#   the reward with the estimator's velocity: vel_seed (the seed reward, K1 = 5), vel_yaw (the onboard
#   reward, a sweep over its yaw-rate weight K2), no_yaw (the onboard reward without its yaw-rate and
#   sideways terms, no estimator), no_heading (the specialist without the heading the preset
#   observes and pays K7 -0.1 on 1 - cos yaw since 2026-12-25), odometry (the specialist that also
#   observes the dead-reckoned path error and is paid its movement incentive on the reference path:
#   a 2 cm / 3 cm kernel; trained to its time cap: for the COM target; run 10: its robots were
#   15-23 cm RMS off the path, where that kernel pays nothing), odometry_wide (the same on a
#   20 cm / 20 cm kernel, which still pays off the path)
#   joystick, joystick_go2: `--preset joystick` (velocity commands, the command reward, every single
#   fault) on our robot and on Go2; joystick_fr_knee: the same with the FR-knee fault only (onsets in
#   [0, 12] s), the stepping stone; then, on a CPU: eval.py --policy P --commands standard
# Then, per job and learner: seed-sim / seed-onset on nominal physics (eval.py) and, where
# eval.py has it, the MJX robustness suite (eval.py --robustness --backend mjx) of the first
# learner (ROBUST=0: none; MATRIX=0: no all-fault matrix either). SEEDS_<job> sets one job's
# population (e.g. SEEDS_onboard_nodr=1).
# EXTRA adds flags to every training run. Results: $OUT/<job>.tgz (the run dir without
# checkpoints and tb/, with the evals; <job>_policies.tgz: written before them), $OUT/<job>.txt (the log's tail and the evals), $OUT/log.txt.
# CPU rehearsal: MJX_QUAD_TINY=1 OUT=/tmp/out JOBS="specialist" bash benchmarks/gpu/onboard_policies.sh
set -u
source benchmarks/gpu/job_dirs.sh
if [ -z "${MJX_QUAD_TINY:-}" ]; then
  source benchmarks/gpu/common.sh; S=""; EV=""
else
  export PYTHONUNBUFFERED=1; TRAIN_TIME=${TRAIN_TIME:-40}; SLACK=${SLACK:-900}  # CPU compiles
  S="--num-envs 4 --batch-size 16 --updates-per-iter 2 --buffer-size 512 --warmup-steps 16 --episode-steps 20 --eval-episodes 1 --eval-every 15"
  EV="--episodes 1 --duration 0.5"
fi
JOBS=${JOBS:-specialist all_fault}
export XLA_PYTHON_CLIENT_PREALLOCATE=false  # concurrent jobs: each takes what it needs, not 75 % of the card
W=/tmp/onboard; rm -rf $W; mkdir -p $W $OUT
declare -A ARGS=([specialist]="" [all_fault]="--fault random --random-onset 0..5"
                 [go2]="--robot go2 --fault random --random-onset 0..5"
                 [all_fault_nodr]="--fault random --random-onset 0..5 --dr none"
                 [onboard_nodr]="--dr none" [privileged_dr]="--obs privileged" [body_vel]="--observe-body-vel 1"
                 [vel_seed]="--observe-body-vel 1 --reward seed --reward-weights 5,-20,-50,25"
                 [vel_yaw]="--observe-body-vel 1 --sweep lateral_weight=0,-0.05,-0.2 --sway-weight -1"
                 [no_yaw]="--reward-weights 5,0,-50,25 --sway-weight 0"
                 [no_heading]="--observe-heading 0 --heading-weight 0"
                 [odometry]="--observe-odometry 1 --pay-on-path 1 --track-sigma 0.02 --lateral-sigma 0.03 --gait-consecutive 1000"
                 [odometry_wide]="--observe-odometry 1 --pay-on-path 1 --track-sigma 0.2 --lateral-sigma 0.2 --gait-consecutive 1000"
                 [joystick]="" [joystick_go2]="--robot go2" [joystick_fr_knee]="--fault FR_knee:free@0..12")
declare -A PRESET=([joystick]=joystick [joystick_go2]=joystick [joystick_fr_knee]=joystick)  # the rest: --preset onboard
for job in $JOBS; do
  mkdir -p $W/$job; P=SEEDS_$job; POP="--population ${!P:-${SEEDS:-3}}"
  [[ "${ARGS[$job]}" == *--sweep* ]] && POP="--seeds ${!P:-1}"  # a sweep's learners: its grid x seeds
  ( timeout $(( ${TRAIN_TIME:-420} + ${SLACK:-150} )) python train.py --preset ${PRESET[$job]:-onboard} ${ARGS[$job]} \
      $POP --export-all --max-time ${TRAIN_TIME:-420} $S ${EXTRA:-} \
      --compile-cache $W/cache_$job --out $W/$job/run > $W/$job/train.log 2>&1
    echo "train.py rc $?" >> $W/$job/train.log ) &
done
wait
for job in $JOBS; do  # the policies and logs first, so that an eval cut by the call's limit loses none
  R=$W/$job/run
  tar czf $OUT/${job}_policies.tgz -C $W --exclude=checkpoints --exclude=tb --exclude=replay $job
done
for job in $JOBS; do
  R=$W/$job/run; T=$OUT/$job.txt
  grep -E "robots on|first iteration|gait eval|stopped|=>|seed-|rank|learner" $W/$job/train.log | tail -n 40 > $T
  grep -E "st/s" $W/$job/train.log | tail -n 4 >> $T
  for pol in $(job_policies $R); do
    [ -d "$pol" ] || continue
    m=$(job_member $pol); echo "== $job $m" >> $T
    EC="--compile-cache $W/cache_eval"  # one compile per job: its learners share the shapes
    python eval.py --policy $pol --scenario seed-sim $EV $EC --out $W/$job/eval_$m >> $T 2>&1
    [ $job = specialist ] || [ "${MATRIX:-1}" = 0 ] || python eval.py --policy $pol --matrix --onset 1..5 $EV $EC --out $W/$job/matrix_$m >> $T 2>&1
    if [ "${ROBUST:-1}" = 1 ] && [ $m = m0 ]; then
      python eval.py --policy $pol --robustness --backend mjx $EV $EC --out $W/$job/robust_$m >> $T 2>&1
    fi
  done
  pack_job $W $job $OUT
  cat $T
done > $OUT/log.txt 2>&1
cat $OUT/log.txt
