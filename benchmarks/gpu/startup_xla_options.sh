# Ours' start-up (GPU run 17: 43-49 s of iteration compile on an H200, most of ours' 75-82 s to the
# return 20) under XLA compile options of ours' own jits (`run.py --peer-ours-xla-options`, i.e.
# TrainConfig.xla_options): one ours-only peers run per variant, each its own process and an
# emptied JAX cache dir, 12-s epochs as in the 180 s / 16 evals suite (budget 96 s, 9 evals: the run
# ends at its first eval past 96 s, two or three trained evals in, so at least one epoch after the
# first, which shares the card with the step-0 eval, gives the training's own rate). The shared
# evaluator keeps XLA's defaults, so the step-0 eval's compile is the same work in every variant.
# Run 17's process-wide autotune 0 cut the compile by 16 s but ran training 3.2x slower; the
# variants try to keep the saving with cuBLAS' heuristics (Triton's GEMMs off) and with
# autotuning's checks off (level 1). Four variants of about
# 110-125 s each (~500 s with the wheels' install) fill one device call; run 17's three seeds give
# the default's spread (its compile 43-49 s on an H200). `autotune1` runs only when named.
# SEED (default 1), ROW_TIMEOUT (default 140 s) per variant; VARIANTS="name ..." runs those only.
# Results: $OUT/startup_<variant>.{json,txt} and $OUT/startup.md (summarize_startup.py's table).
# CPU rehearsal: MJX_QUAD_TINY=1 OUT=/tmp/out bash benchmarks/gpu/startup_xla_options.sh
set -u
if [ -z "${MJX_QUAD_TINY:-}" ]; then
  source benchmarks/gpu/common.sh > /dev/null
  A="--peer-budget 96 --peer-evals 9"
else
  export PYTHONUNBUFFERED=1; A="--smoke"
fi
mkdir -p $OUT
args=()
while IFS='|' read -r name opts; do
  case " ${VARIANTS:-default no_triton_autotune0 no_triton_autotune1 no_triton_gemm} " in
    *" $name "*) ;; *) continue ;; esac
  echo "== $name: ours' XLA options '$opts'"
  rm -rf /tmp/startup_cache_$name $OUT/startup_$name.json  # cold: no compile of an earlier run
  timeout ${ROW_TIMEOUT:-140} python benchmarks/run.py --suite peers --peer-methods ours $A \
    --seed ${SEED:-1} --cache-dir /tmp/startup_cache_$name ${opts:+--peer-ours-xla-options $opts} \
    --json $OUT/startup_$name.json > $OUT/startup_$name.txt 2>&1 || echo "   $name: rc $?"
  grep -v "^WARNING" $OUT/startup_$name.txt | grep "ours_td3" | head -4
  args+=("$name=$OUT/startup_$name.json")  # a failed variant's row says so
done <<'LIST'
default|
no_triton_autotune0|xla_gpu_enable_triton_gemm=false,xla_gpu_autotune_level=0
no_triton_autotune1|xla_gpu_enable_triton_gemm=false,xla_gpu_autotune_level=1
no_triton_gemm|xla_gpu_enable_triton_gemm=false
autotune1|xla_gpu_autotune_level=1
LIST
[ ${#args[@]} -gt 0 ] && python benchmarks/gpu/summarize_startup.py "${args[@]}" | tee $OUT/startup.md
