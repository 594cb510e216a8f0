#!/usr/bin/env bash
# Two or more builds of `benches/morph_min.rs` timed against each other: ROUNDS rounds, each
# running every build once (8 morphs a level), so that all meet the same drift of a shared
# machine. Prints, per level and build, the minimum over all rounds and the median of the
# rounds' minima.
#
# Usage: benches/morph_ab.sh ROUNDS ASSET layers|bare BINARY...
#   where a BINARY is the executable `cargo bench --bench morph_min --no-run` names, copied
#   aside at each revision, e.g.
#   benches/morph_ab.sh 25 assets/sprites/statue bare /tmp/morph_min.old /tmp/morph_min.new
set -euo pipefail
[ $# -ge 4 ] || { sed -n '2,11p' "$0"; exit 2; }
rounds=$1 asset=$2 mode=$3
shift 3
for i in $(seq "$rounds"); do
  for b in "$@"; do
    RAYON_NUM_THREADS=1 "$b" "$asset" "$mode" 8 | awk -v b="$(basename "$b")" '{print b, $2, $4}'
  done
done | python3 -c '
import sys, statistics as S
d = {}
for l in sys.stdin:
    b, lv, t = l.split()
    d.setdefault((lv, b), []).append(float(t))
for (lv, b), v in sorted(d.items()):
    print(f"level {lv} {b:24s} min {min(v):.3f} ms  median of minima {S.median(v):.3f}  ({len(v)} rounds)")'
