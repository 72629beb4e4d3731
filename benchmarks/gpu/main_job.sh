# Measures the README's main job alone on the GPU (time to gait as a user sees it): `python train.py`
# with its defaults (on a GPU: the fast preset at 2048 robots, gait stop, final eval of the exported
# policy), capped at MAIN_TIME s (default 200) so that the call keeps room for what follows.
# SEEDS (default "0") run one after the other, each alone on the card (the median over seeds the
# issue asks for); EXTRA adds flags to every run (e.g. EXTRA="--compute-dtype bfloat16"; not --seed).
# EXTRA="--population 3" (e.g. with --preset seed) trains seeds 0-2 as one population in one
# process instead: summary.txt then lists every learner and the median over them (sharing the card).
# CACHE=fresh (default): each seed compiles from an empty compilation cache, as a user's first run
# on a bare machine; CACHE=shared: one cache for all seeds (the seeds after the first load it, as
# a user's later runs do). With --impl warp the cache also holds MuJoCo Warp's kernels (DIR/warp,
# mjx_quad/train/compile_cache.py): with it cached an H100's first Warp iteration took 18.5 s
# against 76 s compiling (2026-12-22).
# Each seed may take MAIN_TIME + 90 s: keep len(SEEDS) * (MAIN_TIME + 90) under the call's limit.
# Results: $OUT/main.tgz holding main/s<seed>/ (train.log, metrics.jsonl, result.json or with
# --population sweep.json, final_eval.json, config.json, policy/), re-packed after every seed (a call
# returns at most 8 files, and one cut at its limit still returns the seeds done), and
# $OUT/summary.txt (per seed and the median [min, max]: benchmarks/gpu/summarize_main.py).
# Exits 1 when train.py failed (or its guard cut it) for any seed, after packing what there is.
# CPU rehearsal: MJX_QUAD_TINY=1 OUT=/tmp/out SEEDS="0 1" bash benchmarks/gpu/main_job.sh
set -u
if [ -z "${MJX_QUAD_TINY:-}" ]; then
  source benchmarks/gpu/common.sh; S=""
else
  export PYTHONUNBUFFERED=1; MAIN_TIME=${MAIN_TIME:-60}
  S="--num-envs 4 --batch-size 16 --updates-per-iter 2 --buffer-size 512 --warmup-steps 16 --episode-steps 20 --eval-episodes 1"
fi
W=/tmp/main_job; rm -rf $W; mkdir -p $OUT
for seed in ${SEEDS:-0}; do
  R=/tmp/R_main_s$seed; D=$W/main/s$seed; rm -rf $R; mkdir -p $D
  C=$W/cache; [ "${CACHE:-fresh}" = shared ] || C=$W/cache_s$seed
  timeout $(( ${MAIN_TIME:-200} + 90 )) python train.py --max-time ${MAIN_TIME:-200} --seed $seed $S \
    --compile-cache $C ${EXTRA:-} --out $R > $D/train.log 2>&1
  rc=$?; echo "train.py rc $rc" >> $D/train.log; [ $rc -eq 0 ] || failed="${failed:-}$seed "
  for f in metrics.jsonl result.json sweep.json final_eval.json config.json; do cp $R/$f $D/ 2>/dev/null; done
  cp -r $R/policy $D/ 2>/dev/null
  grep -E "preset|robots on|first iteration|gait eval|stopped|=>|seed-" $D/train.log | tail -n 12
  python benchmarks/gpu/summarize_main.py $W/main > $OUT/summary.txt 2>&1
  tar czf $OUT/main.tgz.part -C $W main && mv $OUT/main.tgz.part $OUT/main.tgz  # a cut call keeps the last whole one
done
cat $OUT/summary.txt
[ -z "${failed:-}" ] || { echo "main_job.sh: train.py failed for seed(s) ${failed}(see main/s<seed>/train.log)"; exit 1; }
