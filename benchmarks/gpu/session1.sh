# First GPU session: three trainings side by side on one GPU (each 30% of its memory), 420 s each:
#   A  fr_knee_free specialist, the seed reward exactly
#   B  fr_knee_free specialist, the seed reward + a fall penalty of -10
#   C  random faults of all joints, seed reward + fall penalty -10
# The specialist's onsets are drawn in [0, 12] s, so ~17% of its episodes stay healthy and the
# rest lose the knee at some time: one policy serves seed-sim (onset 0) and seed-onset (0.2 s).
# Results come back as $OUT/{A,B,C}.tgz (run dir without tb/, plus train.log).
source benchmarks/gpu/common.sh
export XLA_PYTHON_CLIENT_MEM_FRACTION=0.3
run() {  # name, args...
  name=$1; shift
  python train.py --num-envs 2048 --updates-per-iter 16 --out /tmp/$name --max-time 420 --log-every 15 \
    --checkpoint-every 120 "$@" > /tmp/$name.log 2>&1
  grep -v warp /tmp/$name.log > /tmp/$name/train.log
  tar czf $OUT/$name.tgz --exclude tb -C /tmp $name
}
run A --fault FR_knee:free@0..12 &
run B --fault FR_knee:free@0..12 --fall-penalty -10 &
run C --fault random --fall-penalty -10 &
wait
for n in A B C; do echo "== $n"; grep -v warp /tmp/$n.log | head -5; grep -v warp /tmp/$n.log | tail -4; done
