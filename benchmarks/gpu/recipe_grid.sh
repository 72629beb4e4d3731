# Issue 9's recipe grid on the GPU: several variants of the default recipe, one after the other,
# each as benchmarks/gpu/main_job.sh runs it (one process, the README's main job plus the variant's
# flags), each into $OUT/<name>/ (main.tgz, summary.txt) with its log in $OUT/<name>.txt.
#   VARIANTS   "name:flags|name:flags|..."; e.g. shape-changing settings as populations of 3 seeds:
#              VARIANTS="ctrl:--population 3|nstep3:--population 3 --n-step 3"
#              (a population shares the card: compare a variant with the control of the same call)
#              or scalar hyperparameters as one population: "tg:--sweep benchmarks/gpu/sweeps/tau_gamma.json"
#   MAIN_TIME  each variant's --max-time (default 150); each may take MAIN_TIME + 90 s (main_job.sh's guard)
# A call returns at most 8 files: keep VARIANTS to 3 (2 files each) plus this script's own output.
# CPU rehearsal: MJX_QUAD_TINY=1 OUT=/tmp/out VARIANTS="a:--population 2|b:--population 2 --n-step 3" \
#   MAIN_TIME=30 bash benchmarks/gpu/recipe_grid.sh
set -u
[ -n "${VARIANTS:-}" ] || { echo "recipe_grid.sh: set VARIANTS=\"name:flags|...\""; exit 2; }
O=$OUT
IFS='|' read -ra VS <<< "$VARIANTS"
for v in "${VS[@]}"; do  # every variant checked before the first one runs
  name=${v%%:*}
  [ -n "$name" ] && [ "$name" != "$v" ] || { echo "recipe_grid.sh: variant '$v' is not name:flags"; exit 2; }
done
for v in "${VS[@]}"; do
  name=${v%%:*}; flags=${v#*:}
  echo "== $name: $flags (max-time ${MAIN_TIME:-150} s) $(date -u +%T)"
  OUT=$O/$name SEEDS=0 MAIN_TIME=${MAIN_TIME:-150} EXTRA="$flags" bash benchmarks/gpu/main_job.sh > $O/$name.txt 2>&1
  tail -n 8 $O/$name.txt
done
