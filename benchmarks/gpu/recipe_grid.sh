# Issue 9's recipe grid on the GPU: several variants of the default recipe, one after the other,
# each as benchmarks/gpu/main_job.sh runs it (one process, the README's main job plus the variant's
# flags), each into $GRID_WORK/<name>/ (main.tgz, summary.txt) with its log in $GRID_WORK/<name>.txt
# (GRID_WORK default /tmp/recipe_grid). $OUT gets two files whatever the number of variants (a call
# returns at most 8): grid.tgz, all of $GRID_WORK, re-packed after every variant (a call cut at its
# limit still returns the variants done), and grid.txt, the tail of each variant's summary.
#   VARIANTS   "name:flags|name:flags|..."; e.g. shape-changing settings as populations of 3 seeds:
#              VARIANTS="ctrl:--population 3|nstep3:--population 3 --n-step 3"
#              (a population shares the card: compare a variant with the control of the same call)
#              or scalar hyperparameters as one population: "tg:--sweep benchmarks/gpu/sweeps/tau_gamma.json"
#              (add --eval-every-steps N to every variant to evaluate them at the same env steps)
#   MAIN_TIME  each variant's --max-time (default 150); each may take MAIN_TIME + 90 s (main_job.sh's guard)
# Exits 1 if any variant's main_job.sh failed (after running the others), 2 on a malformed VARIANTS.
# Tables: python benchmarks/gpu/summarize_grid.py name=<unpacked>/name/main/s0 ... (docs/main_job.md).
# CPU rehearsal: MJX_QUAD_TINY=1 OUT=/tmp/out VARIANTS="a:--population 2|b:--population 2 --n-step 3" \
#   MAIN_TIME=30 bash benchmarks/gpu/recipe_grid.sh
set -u
[ -n "${VARIANTS:-}" ] || { echo "recipe_grid.sh: set VARIANTS=\"name:flags|...\""; exit 2; }
IFS='|' read -ra VS <<< "$VARIANTS"
for v in "${VS[@]}"; do  # every variant checked before the first one runs
  name=${v%%:*}
  [ -n "$name" ] && [ "$name" != "$v" ] || { echo "recipe_grid.sh: variant '$v' is not name:flags"; exit 2; }
done
O=$OUT; G=${GRID_WORK:-/tmp/recipe_grid}
rm -rf "$G"; mkdir -p "$G" "$O"; : > "$O/grid.txt"
failed=""
for v in "${VS[@]}"; do
  name=${v%%:*}; flags=${v#*:}
  echo "== $name: $flags (max-time ${MAIN_TIME:-150} s) $(date -u +%T)" | tee -a "$O/grid.txt"
  OUT="$G/$name" SEEDS=0 MAIN_TIME=${MAIN_TIME:-150} EXTRA="$flags" bash benchmarks/gpu/main_job.sh > "$G/$name.txt" 2>&1 \
    || failed="$failed$name "
  tail -n 8 "$G/$name.txt" | tee -a "$O/grid.txt"
  tar czf "$O/grid.tgz.part" -C "$G" . && mv "$O/grid.tgz.part" "$O/grid.tgz"
done
[ -z "$failed" ] || { echo "recipe_grid.sh: failed: $failed(see $G/<name>.txt)" | tee -a "$O/grid.txt"; exit 1; }
