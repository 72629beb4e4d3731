# Bring warp-lang (149 MB wheel; one device call carries at most 64 MiB with the working tree) to the
# GPU in parts, over consecutive calls that keep the machine warm (it is given back 30 s after a
# call ends): ignored paths already on the machine stay between calls unless a carried path blocks
# them, so each part rides in its own folder.
#   here, once:        bash benchmarks/gpu/warp_parts.sh split     # .warp1/ (12 MiB) .warp2-5/ (~34 MB)
#   call 1:            run(command="<work>", carry=[".whl", ".warp1"])  (tree + both <= 64 MiB)
#   calls 2, 3, 4:     run(command="<work>", carry=[".warp2"]), then [".warp3"], [".warp4"]
#   call 5:            run(command="bash benchmarks/gpu/warp_parts.sh join && <benchmark>",
#                          carry=[".warp5"])
# (sizes: the tree is ~21 MB and .whl 31 MB, so part 1 is small; the others leave ~12 MB of room
# for the tree to grow)
# `join` checks the parts' sha256 against .warp1/SHA256 and installs the wheel into /tmp/site
# (as common.sh does for .whl); then e.g.
#   source benchmarks/gpu/common.sh && python benchmarks/run.py --suite throughput --impl warp ...
set -eu
case "${1:-}" in
  split)
    W=$(ls /tmp/warpwheels/warp_lang-1.19.0-*.whl 2>/dev/null || true)
    [ -n "$W" ] || python3 -m pip download --no-deps --only-binary=:all: --python-version 3.12 \
      --implementation cp --platform manylinux_2_28_x86_64 -d /tmp/warpwheels warp-lang==1.19.0
    W=$(ls /tmp/warpwheels/warp_lang-1.19.0-*.whl)
    rm -rf .warp1 .warp2 .warp3 .warp4 .warp5 /tmp/warpsplit && mkdir -p /tmp/warpsplit
    # part0 (12 MiB) rides with .whl (31 MB) in the first call; parts 1-4 (~34 MB each) alone
    head -c 12M "$W" > /tmp/warpsplit/part0 && tail -c +$((12 * 1048576 + 1)) "$W" > /tmp/warpsplit/rest
    (cd /tmp/warpsplit && split -n 4 -d -a 1 --numeric-suffixes=1 rest part && rm rest)
    for k in 0 1 2 3 4; do mkdir -p .warp$((k + 1)); mv /tmp/warpsplit/part$k .warp$((k + 1))/; done
    (basename "$W"; sha256sum "$W" | cut -d' ' -f1) > .warp1/SHA256
    for k in 1 2 3 4 5; do grep -qx "/.warp$k/" .git/info/exclude || echo "/.warp$k/" >> .git/info/exclude; done
    du -sh .warp*;;
  have)
    ls -la .warp* 2>/dev/null || echo "no parts here yet";;
  join)
    name=$(sed -n 1p .warp1/SHA256); sum=$(sed -n 2p .warp1/SHA256)
    cat .warp1/part0 .warp2/part1 .warp3/part2 .warp4/part3 .warp5/part4 > /tmp/$name
    [ "$(sha256sum /tmp/$name | cut -d' ' -f1)" = "$sum" ] || { echo "warp wheel parts: checksum mismatch"; exit 1; }
    python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site /tmp/$name
    echo "warp-lang installed into /tmp/site";;
  *) echo "usage: bash benchmarks/gpu/warp_parts.sh split|have|join"; exit 2;;
esac
