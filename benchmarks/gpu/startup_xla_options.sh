# Measures ours' start-up (setup, the iteration's compile, when training begins, the step-0 eval,
# the first trained eval, the return 20) under XLA compile options of ours' own jits
# (`run.py --peer-ours-xla-options`, i.e. TrainConfig.xla_options) and the yardstick's first-eval
# compile (`--peer-eval-compile`): one ours-only peers run per variant, each its own process and an
# emptied JAX cache dir, 12-s epochs as in the 180 s / 16 evals suite (budget 96 s, 9 evals: the run
# ends at its first eval past 96 s, two or three trained evals in, so at least one epoch after the
# first, which shares the card with the step-0 eval, gives the training's own rate). The shared
# evaluator keeps XLA's defaults, so the step-0 eval's compile is the same work in every variant.
# Default variants (about 110-125 s each, ~390 s with the wheels' install):
#   default         as the peers suite runs now: on a GPU the yardstick compiles its gait eval beside
#                   its return eval (H100, 2026-12-24, seed 1: ours' step-0 eval ended at 35.7 s
#                   against 53.3 s with the two compiled one after the other)
#   split           ours' iteration as two jits, the env steps and the updates, compiled side by side
#                   (`--peer-ours-split-iteration`; H100, 2026-12-24: training from 49.8 s against
#                   59.3-62.7 s, the return 20 later, 87.7 s against 76-80 s)
#   no_triton_gemm  ours' jits use cuBLAS, not Triton, for their GEMMs (Triton's GEMMs off gave the
#                   TD3 update's best share of the peak, H100, 2026-12-22)
# (`xla_gpu_enable_llvm_module_compilation_parallelism`, valid in jaxlib 0.10.2, is no compile
# option of jaxlib 0.11.2, the device's; TrainConfig.xla_options refuses it in one line.)
# By name only (VARIANTS="..."): eval_serial (the yardstick's two compiles one after the other),
# no_triton_autotune0, no_triton_autotune1, autotune1 (H100, 2026-12-24, seed 1: autotune1 46.9 s of
# compile against the default's 48.4 s, no_triton_autotune1 36.0 s at a 2.9 % lower rate; see
# benchmarks/RESULTS.md and docs/throughput.md).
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
while IFS='|' read -r name opts extra; do
  case " ${VARIANTS:-default split no_triton_gemm} " in
    *" $name "*) ;; *) continue ;; esac
  echo "== $name: ours' XLA options '$opts' $extra"
  rm -rf /tmp/startup_cache_$name $OUT/startup_$name.json  # cold: no compile of an earlier run
  timeout ${ROW_TIMEOUT:-140} python benchmarks/run.py --suite peers --peer-methods ours $A \
    --seed ${SEED:-1} --compile-cache /tmp/startup_cache_$name ${opts:+--peer-ours-xla-options $opts} $extra \
    --json $OUT/startup_$name.json > $OUT/startup_$name.txt 2>&1 || echo "   $name: rc $?"
  grep -v "^WARNING" $OUT/startup_$name.txt | grep "ours_td3" | head -4
  args+=("$name=$OUT/startup_$name.json")  # a failed variant's row says so
done <<'LIST'
default||
split||--peer-ours-split-iteration
eval_serial||--peer-eval-compile serial
no_triton_autotune0|xla_gpu_enable_triton_gemm=false,xla_gpu_autotune_level=0|
no_triton_autotune1|xla_gpu_enable_triton_gemm=false,xla_gpu_autotune_level=1|
no_triton_gemm|xla_gpu_enable_triton_gemm=false|
autotune1|xla_gpu_autotune_level=1|
LIST
[ ${#args[@]} -gt 0 ] && python benchmarks/gpu/summarize_startup.py "${args[@]}" | tee $OUT/startup.md
