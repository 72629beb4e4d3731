cd /work/main && . .venv/bin/activate
for s in 0 1 2; do
  for v in base sig; do
    X=""; [ $v = sig ] && X="--sigma-min 0.2 --sigma-max 0.8"
    echo "$(date -u +%T) start $v s$s" >> /tmp/cpu_sig/progress.txt
    python train.py --seed $s --max-time 600 $X --out /tmp/cpu_sig/${v}_s$s > /tmp/cpu_sig/${v}_s$s.log 2>&1
    echo "$(date -u +%T) end $v s$s rc $?" >> /tmp/cpu_sig/progress.txt
  done
done
