# Bring warp-lang (149 MB wheel; one device call carries at most 64 MiB with the working tree) to the
# GPU in parts, over consecutive calls that keep the machine warm (it is given back 30 s after a
# call ends). A carried path does NOT stay in the repo copy for the next call (measured 2026-12-22:
# .whl and .warp1 carried in call 1 were gone in call 4), but /tmp does (common.sh's /tmp/site
# stayed): so each call copies the part it carries to /tmp/warpparts (`stash`; common.sh does it),
# and `join` gathers the parts from there.
# What travels is a slim repack, not the wheel: the wheel's files less warp/bin/warp-clang.so (the
# LLVM that compiles CPU kernels), warp/examples and warp/tests, as tar.xz: 78.7 MB instead of
# 149 MB, 3 parts (after an empty first one that rides with .whl) instead of 6 at today's tree size.
# Without warp-clang `import warp` works and CUDA kernels compile (NVRTC is in warp.so), but Warp
# has no CPU device: on the GPU machine only GPU rows can use --impl warp (not `--suite cpu`, not
# tests/test_warp.py, which run Warp on the CPU).
#   here, first:  bash benchmarks/gpu/slim_tree.sh on   # docs/ and policies/ stay home: 2 calls, not 4
#                 (and `slim_tree.sh off` after the device calls, before the next commit)
#   here, once:   bash benchmarks/gpu/warp_parts.sh split   # sizes the parts to what fits today
#                 (64 MiB - the working tree - 2 MiB; the first part also leaves room for .whl)
#                 and prints the calls, e.g.
#   call 1:       run(command="source benchmarks/gpu/common.sh; <work>", carry=[".whl", ".warp1"])
#   call k:       run(command="source benchmarks/gpu/common.sh; <work>", carry=[".warpk"])   k = 2 .. N
#   last call:    run(command="source benchmarks/gpu/common.sh && bash benchmarks/gpu/warp_parts.sh join && <benchmark>", carry=[".warpN"])
# (a call that does not source common.sh runs `bash benchmarks/gpu/warp_parts.sh stash` first.)
# `join` checks that every part is there and the sha256 of the joined archive against the MANIFEST
# of .warp1, and unpacks it into /tmp/site (where common.sh installs .whl); then e.g.
#   python benchmarks/run.py --suite throughput --impl warp ...
# `have` lists the parts found (here and in /tmp/warpparts).
set -eu
MIB=1048576
case "${1:-}" in
  split)
    W=$(ls /tmp/warpwheels/warp_lang-1.19.0-*.whl 2>/dev/null || true)
    [ -n "$W" ] || python3 -m pip download --no-deps --only-binary=:all: --python-version 3.12 \
      --implementation cp --platform manylinux_2_28_x86_64 -d /tmp/warpwheels warp-lang==1.19.0
    W=$(ls /tmp/warpwheels/warp_lang-1.19.0-*.whl)
    A=/tmp/warpwheels/$(basename "$W" .whl).slim.tar.xz
    if [ ! -f "$A" ] || [ "$A" -ot "$W" ] || [ "$A" -ot "$0" ]; then  # a new wheel or a new recipe
      python3 - "$W" "$A.tmp" <<'PY'
import io, sys, tarfile, zipfile
DROP = ("warp/bin/warp-clang.so", "warp/examples/", "warp/tests/")
with zipfile.ZipFile(sys.argv[1]) as z, tarfile.open(sys.argv[2], "w:xz", preset=9) as t:
  for info in sorted(z.infolist(), key=lambda i: i.filename):
    if info.is_dir() or info.filename.startswith(DROP):
      continue
    data = z.read(info)
    member = tarfile.TarInfo(info.filename)
    member.size, member.mode = len(data), 0o644
    t.addfile(member, io.BytesIO(data))
PY
      mv "$A.tmp" "$A"
    fi
    W=$A
    tree=$(git ls-files -co --exclude-standard -z | xargs -0 du -cb | tail -1 | cut -f1)
    whl=$(du -cb .whl/*.whl 2>/dev/null | tail -1 | cut -f1 || echo 0)
    cap=$((64 * MIB - tree - 2 * MIB))  # one part alone in a call
    first=$((cap - whl))                 # the part that rides with .whl in call 1
    [ $cap -gt $((4 * MIB)) ] || { echo "the working tree ($tree bytes) leaves no room for a part"; exit 1; }
    [ $first -gt 0 ] || first=0
    [ $((tree + whl)) -le $((64 * MIB - MIB / 2)) ] || { echo "the working tree ($tree bytes) and .whl ($whl bytes) leave call 1 under 0.5 MiB of room: bash benchmarks/gpu/slim_tree.sh on (docs/ and policies/ stay home)"; exit 1; }
    size=$(stat -c %s "$W")
    rm -rf .warp[0-9]* /tmp/warpsplit && mkdir -p /tmp/warpsplit
    head -c $first "$W" > /tmp/warpsplit/part0
    tail -c +$((first + 1)) "$W" | (cd /tmp/warpsplit && split -b $cap -d -a 2 - rest)
    n=1; mkdir -p .warp1 && mv /tmp/warpsplit/part0 .warp1/part0
    for f in /tmp/warpsplit/rest*; do
      n=$((n + 1)); mkdir -p .warp$n && mv "$f" .warp$n/part$((n - 1))
    done
    printf '%s\n%s\n%s\n' "$(basename "$W")" "$(sha256sum "$W" | cut -d' ' -f1)" "$n" > .warp1/MANIFEST
    for k in $(seq 1 $n); do grep -qx "/.warp$k/" .git/info/exclude || echo "/.warp$k/" >> .git/info/exclude; done
    echo "warp-lang (slim tar.xz) $size bytes in $n parts (tree $tree bytes, .whl $whl bytes, at most $cap bytes a call; call 1 leaves $((64 * MIB - tree - whl)) bytes of room):"
    du -b .warp[0-9]*/part* | sed 's/^/  /'
    echo "each call sources benchmarks/gpu/common.sh (it stashes the part carried in /tmp/warpparts)"
    echo "call 1: carry [\".whl\", \".warp1\"]"
    for k in $(seq 2 $n); do echo "call $k: carry [\".warp$k\"]"; done
    echo "call $n also: bash benchmarks/gpu/warp_parts.sh join";;
  stash)  # copy the parts this call carries to /tmp/warpparts, where the next call finds them
    S=${WARP_STASH:-/tmp/warpparts}
    for d in .warp[0-9]*; do
      [ -d "$d" ] || continue
      mkdir -p "$S/$d" && cp -p "$d"/* "$S/$d"/ && echo "warp parts: stashed $d in $S"
    done;;
  have)
    ls -la .warp[0-9]* ${WARP_STASH:-/tmp/warpparts}/.warp[0-9]* 2>/dev/null || echo "no parts here yet";;
  join)
    S=${WARP_STASH:-/tmp/warpparts}
    find_part() { for r in . "$S"; do [ -f "$r/$1" ] && { echo "$r/$1"; return 0; }; done; return 0; }
    m=$(find_part .warp1/MANIFEST)
    [ -n "$m" ] || { echo "warp parts: no .warp1/MANIFEST here or in $S (carry .warp1 in a call on this machine)"; exit 1; }
    name=$(sed -n 1p $m); sum=$(sed -n 2p $m); n=$(sed -n 3p $m)
    parts=""
    for k in $(seq 1 $n); do
      p=$(find_part .warp$k/part$((k - 1)))
      [ -n "$p" ] || { echo "warp parts: .warp$k/part$((k - 1)) is missing here and in $S (carry .warp$k in a call on this machine)"; exit 1; }
      parts="$parts $p"
    done
    cat $parts > /tmp/$name
    [ "$(sha256sum /tmp/$name | cut -d' ' -f1)" = "$sum" ] || { echo "warp parts: checksum mismatch"; exit 1; }
    [ -n "${WARP_JOIN_ONLY:-}" ] && { echo "joined /tmp/$name"; exit 0; }
    mkdir -p /tmp/site
    python3 -c "import sys, tarfile; tarfile.open(sys.argv[1], 'r:xz').extractall(sys.argv[2], filter='data')" /tmp/$name /tmp/site
    echo "warp-lang unpacked into /tmp/site";;
  *) echo "usage: bash benchmarks/gpu/warp_parts.sh split|stash|have|join"; exit 2;;
esac
