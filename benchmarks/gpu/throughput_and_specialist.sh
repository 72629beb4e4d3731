# The GPU session (one call, ~8 min): the throughput rows at 2048 robots (solo GPU), then the
# fr_knee_free specialist trained solo for 300 s with the seed reward + a fall penalty of -10 and
# fault onsets drawn in [0, 12] s (so ~17% of episodes stay healthy and the rest lose the knee at
# some time: one policy for seed-sim (onset 0) and seed-onset (0.2 s)), then evaluated.
# Results: $OUT/bench.{txt,json}, $OUT/B.tgz (run dir without tb/, train.log, eval dirs).
source benchmarks/gpu/common.sh
timeout 80 python benchmarks/run.py --suite throughput --num-envs 2048 --repeats 3 --json $OUT/bench.json \
  2>&1 | grep -v warp | tee $OUT/bench.txt
python train.py --num-envs 2048 --updates-per-iter 16 --fault FR_knee:free@0..12 --fall-penalty -10 \
  --out /tmp/B --max-time 280 --log-every 15 --checkpoint-every 100 2>&1 | grep -v warp > /tmp/B.log
cp /tmp/B.log /tmp/B/train.log; tail -4 /tmp/B.log
tar czf $OUT/B.tgz --exclude tb -C /tmp B
timeout 60 python eval.py --policy /tmp/B/policy --scenario seed-sim --out /tmp/B/eval_sim 2>&1 | grep -v warp | tail -12
timeout 40 python eval.py --policy /tmp/B/policy --scenario seed-onset --out /tmp/B/eval_onset 2>&1 | grep -v warp | tail -3
tar czf $OUT/B_eval.tgz -C /tmp/B eval_sim eval_onset
