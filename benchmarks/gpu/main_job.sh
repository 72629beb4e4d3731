# The README's main job alone on the GPU (issue 9: time to gait as a user sees it): `python train.py`
# with its defaults (on a GPU: the fast preset at 2048 robots, gait stop, final eval of the exported
# policy), capped at MAIN_TIME s (default 200) so that the call keeps room for what follows.
# Results: $OUT/main/ (log, metrics.jsonl, sweep.json, final_eval.json, policy/).
# CPU rehearsal: MJX_QUAD_TINY=1 OUT=/tmp/out bash benchmarks/gpu/main_job.sh
set -u
if [ -z "${MJX_QUAD_TINY:-}" ]; then
  source benchmarks/gpu/common.sh; S=""
else
  export PYTHONUNBUFFERED=1; MAIN_TIME=${MAIN_TIME:-60}
  S="--num-envs 4 --batch-size 16 --updates-per-iter 2 --buffer-size 512 --warmup-steps 16 --episode-steps 20 --eval-episodes 1"
fi
R=/tmp/R_main; rm -rf $R; mkdir -p $OUT/main
timeout $(( ${MAIN_TIME:-200} + 90 )) python train.py --max-time ${MAIN_TIME:-200} $S --out $R > $OUT/main/train.log 2>&1
echo "train.py rc $?" >> $OUT/main/train.log
for f in metrics.jsonl sweep.json final_eval.json config.json; do cp $R/$f $OUT/main/ 2>/dev/null; done
cp -r $R/policy $OUT/main/ 2>/dev/null
grep -E "preset|robots on|first iteration|gait eval|stopped|=>|seed-" $OUT/main/train.log | tail -n 25
