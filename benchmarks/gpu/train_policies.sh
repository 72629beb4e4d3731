# Train the shipped policies with the default recipe (one device call, ~9.5 min), four processes
# sharing the GPU, each a population of seeds (learners vmapped in one jit), each stopping at the
# gait stop or --max-time; every learner's best policy is exported (--export-all):
#   S  the FR-knee free-swing specialist (the README's main job), 3 seeds
#   U  one policy for every single-joint fault, fault flags observed, onsets in [0, 5] s, 3 seeds
#   H  the same without fault flags: observation history H = 4 instead, 3 seeds
#   G  the FR-knee specialist on the vendored Unitree Go2 (--robot go2), 2 seeds
# Then the best learner of each is evaluated: S and G on seed-sim / seed-onset and the matrix,
# U and H on the matrix with onsets drawn in [0, 5] s (MJX), U also on native MuJoCo.
# Concurrent processes slow each other down: wall-clock here is an upper bound of a solo run's.
# Results: $OUT/log.txt, $OUT/policies.tgz (run dirs without tb/ and checkpoints, eval dirs).
# CPU rehearsal: MJX_QUAD_TINY=1 OUT=/tmp/out bash benchmarks/gpu/train_policies.sh
set -u
if [ -z "${MJX_QUAD_TINY:-}" ]; then
  source benchmarks/gpu/common.sh
  export XLA_PYTHON_CLIENT_PREALLOCATE=false
  N=2048; T=${TRAIN_TIME:-330}; S=""; R=/tmp/P; E=32; NE=8
else
  export PYTHONUNBUFFERED=1
  N=4; T=90; R=/tmp/P_tiny; E=2; NE=1
  S="--batch-size 16 --updates-per-iter 2 --buffer-size 512 --warmup-steps 16 --episode-steps 20 --eval-episodes 1"
fi
rm -rf $R; mkdir -p $R
common="--num-envs $N --max-time $T --eval-every 20 --log-every 30 --checkpoint-every 1e9 --export-all --final-eval 0 ${EXTRA:-}"
uni="--fault random --random-onset 0,5"
python train.py $common $S --population 3 --out $R/S > $R/S.log 2>&1 &
python train.py $common $S $uni --population 3 --out $R/U > $R/U.log 2>&1 &
python train.py $common $S $uni --observe-fault 0 --history 4 --population 3 --out $R/H > $R/H.log 2>&1 &
python train.py $common $S --robot go2 --population 2 --out $R/G > $R/G.log 2>&1 &
wait
ev() { timeout ${2:-90} python eval.py --quiet --policy $R/$1/policy "${@:3}" >> $R/eval.log 2>&1 || echo "eval $1 ${*:3}: rc $?" >> $R/eval.log; }
for x in S G; do
  ev $x 60 --scenario seed-sim --out $R/$x/eval/seed-sim
  ev $x 60 --scenario seed-onset --out $R/$x/eval/seed-onset
  ev $x 60 --matrix --episodes $E --out $R/$x/eval/matrix
done
for x in U H; do ev $x 70 --matrix --episodes $E --onset 0..5 --out $R/$x/eval/matrix; done
ev U 100 --matrix --episodes $NE --onset 0..5 --backend mujoco --out $R/U/eval/matrix_native
python - $R > $OUT/log.txt 2>&1 <<'PY'
import json, os, sys
R = sys.argv[1]
for x in "SUHG":
  print(f"=== {x}")
  try:
    print("\n".join([l for l in open(f"{R}/{x}.log").read().splitlines() if not l.startswith("[")][-20:]))
  except OSError as e:
    print(e)
  for name in ("seed-sim", "seed-onset"):
    p = f"{R}/{x}/eval/{name}/metrics.json"
    if os.path.exists(p):
      m = json.load(open(p))
      print(name, "faulty", {k: m["faulty"].get(k) for k in ("fell", "mean_speed_mps", "max_dx_mm", "max_dy_mm")},
            "healthy", {k: m["healthy"].get(k) for k in ("fell", "mean_speed_mps")})
  for name in ("matrix", "matrix_native"):
    p = f"{R}/{x}/eval/{name}/matrix.json"
    if os.path.exists(p):
      m = json.load(open(p))
      cells = {f"{j}:{k}": c for j, d in m["matrix"].items() for k, c in d.items()}
      sr = [c["success_rate"] for c in cells.values()] + [m["healthy"]["success_rate"]]
      sp = [c["mean_speed_mps"] for c in cells.values()] + [m["healthy"]["mean_speed_mps"]]
      worst = min(cells, key=lambda c: cells[c]["success_rate"])
      print(f"{name}: mean success {sum(sr) / len(sr):.3f}, min {min(sr):.3f} ({worst}), FR_knee:free "
            f"{cells['FR_knee:free']['success_rate']:.3f}, healthy {m['healthy']['success_rate']:.3f}, "
            f"speed min {min(sp):.3f} max {max(sp):.3f} m/s, episodes {m['episodes']}, onset {m['onset_s']}")
PY
tail -30 $R/eval.log >> $OUT/log.txt
cat $OUT/log.txt
nvidia-smi --query-gpu=name --format=csv,noheader 2>/dev/null
tar czf $OUT/policies.tgz --exclude tb --exclude checkpoints -C $R .
ls -la $OUT
