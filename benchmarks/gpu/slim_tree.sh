# Shrink what a device call sends (tracked + untracked-not-ignored files, 64 MiB with what it
# carries) by leaving folders the GPU never reads out of it, on disk untouched: the working tree
# was 36.4 MB on 2026-12-22 (docs/ and policies/ 34.6 MB of it), which left call 1 0.1 MB beside
# .whl (30.6 MB) and made Warp's parts (benchmarks/gpu/warp_parts.sh) take 4 calls; slimmed, 1.8 MB
# and 2 calls (2026-12-22).
#   bash benchmarks/gpu/slim_tree.sh on       # before the device calls (then warp_parts.sh split)
#   bash benchmarks/gpu/slim_tree.sh off      # after them: the index is HEAD's again for those folders
#   bash benchmarks/gpu/slim_tree.sh status
# `on` takes SLIM_DIRS (default "docs policies"; benchmarks/detector.py reads policies/, keep it
# then) out of the index (`git rm --cached`: the files stay) and ignores them in .git/info/exclude;
# it refuses while anything is staged, so nothing else rides on the change. While on, a pre-commit
# hook refuses every commit (one would record the folders as deleted). `off` drops the exclude
# lines and the hook and restores those index entries from HEAD (`git reset -- DIRS`): edits made
# to the files meanwhile stay, unstaged, as they were.
set -eu
cd "$(git rev-parse --show-toplevel)"
G=$(git rev-parse --git-dir)
STATE=$G/mjx_quad_slim_tree
HOOK=$G/hooks/pre-commit
BEGIN="# slim_tree.sh: begin"; END="# slim_tree.sh: end"
tree_bytes() { git ls-files -co --exclude-standard -z | xargs -0 -r du -cb 2>/dev/null | tail -1 | cut -f1; }
case "${1:-}" in
  on)
    [ ! -f "$STATE" ] || { echo "slim_tree: already on ($(cat "$STATE")); 'off' first"; exit 1; }
    git diff --cached --quiet || { echo "slim_tree: something is staged; commit or unstage it first"; exit 1; }
    dirs=${SLIM_DIRS:-docs policies}
    for d in $dirs; do
      [ -n "$(git ls-files -- "$d" | head -1)" ] || { echo "slim_tree: no tracked files under '$d'"; exit 1; }
    done
    before=$(tree_bytes)
    [ ! -e "$HOOK" ] || { echo "slim_tree: $HOOK exists; not replacing it"; exit 1; }
    mkdir -p "$G/hooks"
    printf '#!/bin/sh\necho "slim_tree.sh is on (%s out of the index): run bash benchmarks/gpu/slim_tree.sh off before committing" >&2\nexit 1\n' "$dirs" > "$HOOK"
    chmod +x "$HOOK"
    echo "$dirs" > "$STATE"
    { echo "$BEGIN"; for d in $dirs; do echo "/$d/"; done; echo "$END"; } >> "$G/info/exclude"
    git rm -r -q --cached -- $dirs
    echo "slim_tree: on ($dirs out of the index, on disk as before); working tree $before -> $(tree_bytes) bytes";;
  off)
    [ -f "$STATE" ] || { echo "slim_tree: not on"; exit 0; }
    dirs=$(cat "$STATE")
    sed -i "/^$BEGIN\$/,/^$END\$/d" "$G/info/exclude"
    git reset -q -- $dirs
    rm -f "$HOOK" "$STATE"
    echo "slim_tree: off ($dirs back in the index); working tree $(tree_bytes) bytes";;
  status)
    if [ -f "$STATE" ]; then echo "slim_tree: on ($(cat "$STATE"))"; else echo "slim_tree: off"; fi
    echo "working tree $(tree_bytes) bytes";;
  *) echo "usage: bash benchmarks/gpu/slim_tree.sh on|off|status"; exit 2;;
esac
