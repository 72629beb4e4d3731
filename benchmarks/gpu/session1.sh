# The GPU session: the throughput rows at 2048 robots (solo), then two trainings side by side on one GPU (each 45%
# of its memory, 270 s each), then each policy evaluated:
#   B  fr_knee_free specialist, seed reward + fall penalty -10, onsets in [0, 12] s -> seed-sim, seed-onset
#   C  random faults of all joints, seed reward + fall penalty -10                  -> matrix
# The specialist's onsets are drawn in [0, 12] s, so ~17% of its episodes stay healthy and the
# rest lose the knee at some time: one policy serves seed-sim (onset 0) and seed-onset (0.2 s).
# Results: $OUT/bench.{txt,json}, $OUT/{B,C}.tgz (run dir without tb/, train.log, eval dirs).
source benchmarks/gpu/common.sh
timeout 125 python benchmarks/run.py --suite throughput --num-envs 2048 --repeats 3 --json $OUT/bench.json \
  2>&1 | grep -v warp | tee $OUT/bench.txt
export XLA_PYTHON_CLIENT_MEM_FRACTION=0.45
run() {  # name, eval-kind, train args...
  name=$1; kind=$2; shift 2
  python train.py --num-envs 2048 --updates-per-iter 16 --out /tmp/$name --max-time 270 --log-every 15 \
    --checkpoint-every 100 "$@" > /tmp/$name.log 2>&1
  grep -v warp /tmp/$name.log > /tmp/$name/train.log
  if [ $kind = gait ]; then
    python eval.py --policy /tmp/$name/policy --scenario seed-sim --out /tmp/$name/eval_sim --quiet
    python eval.py --policy /tmp/$name/policy --scenario seed-onset --out /tmp/$name/eval_onset
  else
    python eval.py --policy /tmp/$name/policy --matrix --episodes 32 --out /tmp/$name/eval_matrix
  fi > /tmp/$name/eval.log 2>&1
  tar czf $OUT/$name.tgz --exclude tb -C /tmp $name
}
run B gait --fault FR_knee:free@0..12 --fall-penalty -10 &
run C matrix --fault random --fall-penalty -10 &
wait
for n in B C; do echo "== $n"; head -4 /tmp/$n/train.log; tail -3 /tmp/$n/train.log; tail -14 /tmp/$n/eval.log; done
