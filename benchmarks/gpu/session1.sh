# First GPU session: throughput probe + the first seed-scenario training run.
source benchmarks/gpu/common.sh
timeout 120 python benchmarks/probe_gpu.py 2048 8192 2>&1 | grep -v warp | tee $OUT/probe.txt
python train.py --num-envs 2048 --out /tmp/run --max-time 330 --log-every 15 --checkpoint-every 120 2>&1 \
  | grep -v warp | tee $OUT/train.log
cp /tmp/run/metrics.jsonl $OUT/
tar czf $OUT/run.tgz --exclude tb -C /tmp run
