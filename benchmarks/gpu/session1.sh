# First GPU session: throughput probe, then three 300 s training runs side by side on one GPU
# (each with 30% of its memory) to compare reward variants. Results: $OUT/{probe.txt,A,B,C}.tgz
source benchmarks/gpu/common.sh
timeout 110 python benchmarks/probe_gpu.py 2048 8192 2>&1 | grep -v warp | tee $OUT/probe.txt
export XLA_PYTHON_CLIENT_MEM_FRACTION=0.3
run() {  # name, args...
  name=$1; shift
  python train.py --num-envs 2048 --out /tmp/$name --max-time 300 --log-every 15 --checkpoint-every 150 "$@" \
    > /tmp/$name.log 2>&1
  cp /tmp/$name.log /tmp/$name/train.log
  tar czf $OUT/$name.tgz --exclude tb -C /tmp $name
}
run A &
run B --fall-penalty -5 &
run C --reward matlab &
wait
tail -n 3 /tmp/A.log /tmp/B.log /tmp/C.log
