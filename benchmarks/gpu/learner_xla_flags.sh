# The TD3 update alone (benchmarks/learner.py) under XLA's GPU GEMM flags, one process per variant
# (XLA reads XLA_FLAGS at start): the target is >= 40 % of the dense peak at batch 32k x width
# 1024; an H100 gave 30.4 % (bfloat16) with the defaults (2026-12-22). A flag this jaxlib does not
# know makes its process exit at once ("Unknown flag in XLA_FLAGS"); the script goes on.
# BATCH, WIDTH, DTYPES override the cell; ROW_TIMEOUT (default 150 s) bounds each variant.
# Results: $OUT/learner_flags.txt (every variant's table) and $OUT/learner_flags_<variant>.json.
# CPU rehearsal: MJX_QUAD_TINY=1 OUT=/tmp/out bash benchmarks/gpu/learner_xla_flags.sh
set -u
if [ -z "${MJX_QUAD_TINY:-}" ]; then
  source benchmarks/gpu/common.sh
  A="--batch ${BATCH:-32768} --width ${WIDTH:-1024} --dtype ${DTYPES:-bfloat16 float32}"
else
  export PYTHONUNBUFFERED=1; A="--smoke --dtype float32"
fi
mkdir -p $OUT
while IFS='|' read -r name flags; do
  echo "== $name: XLA_FLAGS='$flags'" | tee -a $OUT/learner_flags.txt
  XLA_FLAGS="$flags" timeout ${ROW_TIMEOUT:-150} python benchmarks/learner.py $A \
    --json $OUT/learner_flags_$name.json >> $OUT/learner_flags.txt 2>&1 || echo "   $name: rc $?" | tee -a $OUT/learner_flags.txt
  tail -n 2 $OUT/learner_flags.txt
done <<'VARIANTS'
default|
cublaslt|--xla_gpu_enable_cublaslt=true
triton_gemm_any|--xla_gpu_triton_gemm_any=true
no_triton_gemm|--xla_gpu_enable_triton_gemm=false
autotune_4|--xla_gpu_autotune_level=4
VARIANTS
