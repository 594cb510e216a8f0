#!/usr/bin/env bash
# Byte-for-byte comparison of two builds' frames: 48 renders (the four scenes of
# assets/scenes, each in six modes and switches, from the scene's camera and one other),
# compared with `cmp`. For changes meant to change no byte (a faster loop, a new schedule).
#
# Usage: benches/bytes.sh OLD_BINARY NEW_BINARY   (run from the repository root)
#   e.g. cp target/release/spritewalk /tmp/old; (change, cargo build --release);
#        benches/bytes.sh /tmp/old target/release/spritewalk
# Prints a line per render that differs or fails, then "fail=0" when all 48 are identical
# (exit status 1 otherwise).
set -uo pipefail
[ $# -eq 2 ] || { sed -n '2,10p' "$0"; exit 2; }
old=$1 new=$2
d=$(mktemp -d)
fail=0
for s in bench-1000 default forest stress; do
  for m in "" "--mode cylinder-literal" "--mode normalmap" "--mode flat" "--no-morph" "--no-occlusion"; do
    for cam in "" "--camera 1.5,2,30"; do
      # shellcheck disable=SC2086
      "$old" render "assets/scenes/$s.toml" --out "$d/a.png" $m $cam >/dev/null 2>&1 || { echo "old failed: $s $m $cam"; fail=1; }
      # shellcheck disable=SC2086
      "$new" render "assets/scenes/$s.toml" --out "$d/b.png" $m $cam >/dev/null 2>&1 || { echo "new failed: $s $m $cam"; fail=1; }
      cmp -s "$d/a.png" "$d/b.png" || { echo "differs: $s $m $cam"; fail=1; }
    done
  done
done
rm -rf "$d"
echo "fail=$fail"
exit "$fail"
