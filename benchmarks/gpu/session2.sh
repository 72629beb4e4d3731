# Second GPU session (right after session1, machine warm): throughput rows + profile + UTD scaling.
source benchmarks/gpu/common.sh
timeout 250 python benchmarks/run.py --suite throughput scaling --num-envs 2048 8192 --utd-num-envs 2048 \
  --profile --repeats 3 --json $OUT/bench.json 2>&1 | grep -v warp | tee $OUT/bench.txt
