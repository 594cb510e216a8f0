#!/usr/bin/env bash
# Counts, not times: the strip pass's instructions and simulated cache misses per frame, from
# valgrind's callgrind, for builds compared on a machine too noisy to time them. The same
# binary and scene give the same instruction counts on every run (the misses move by about
# 0.1%: the heap's addresses, and so the cache sets, differ from run to run).
#
# Usage: benches/counts.sh SCENE FRAMES BINARY... [-- timedemo flags]
#   e.g. benches/counts.sh assets/scenes/bench-1000.toml 3 /tmp/old target/release/spritewalk -- --no-morph
# Needs valgrind (apt-get install valgrind); a minute or two a binary for 3 frames of bench-1000.
#
# Counted: the four stages of every strip (`reset`, `draw_strip`, `fill_strip` and
# `pack_strip`, in their AVX2 clones, so on a CPU with AVX2 and without `--no-avx2`), one
# thread, per timed frame of the timedemo's path (the warm-up frame, the scene's loading and
# the frames' set-up are not counted). The caches simulated are callgrind's first level (the
# machine's: 32 KB, 8-way) and, as its last level, a 512 KB 8-way cache standing for the
# EPYC's L2: a miss there is a load from L3 or memory. The prefetchers are not simulated, so a
# miss costs more when the loads it belongs to are scattered than when they stream.
set -euo pipefail
[ $# -ge 3 ] || { sed -n '2,16p' "$0"; exit 2; }
scene=$1 frames=$2
shift 2
bins=()
while [ $# -gt 0 ] && [ "$1" != "--" ]; do bins+=("$1"); shift; done
[ "${1:-}" = "--" ] && shift
flags=("$@")
command -v valgrind >/dev/null || { echo "counts.sh: valgrind is not installed (apt-get install valgrind)" >&2; exit 1; }
# KEEP=DIR keeps callgrind's files there, for `callgrind_annotate --auto=yes FILE` (per line).
out=${KEEP:-$(mktemp -d)}
mkdir -p "$out"
printf '%-40s %14s %12s %12s %12s\n' binary "instructions" "D1 misses" "L2 misses" "of which rd"
# The timedemo renders a warm-up frame before its FRAMES timed frames, and its first frames
# touch everything for the first time: each build is counted over 1 and over FRAMES + 1 timed
# frames, and the difference, divided by FRAMES, is the cost of a timed frame alone.
count() { # binary, timed frames -> "Ir D1 L2 L2rd" totals of the counted functions
  local f="$out/$(basename "$1").$RANDOM"
  RAYON_NUM_THREADS=1 valgrind --tool=callgrind --callgrind-out-file="$f" --cache-sim=yes \
    --LL=524288,8,64 \
    --toggle-collect='spritewalk::frame::*_dispatched::clone' \
    "$1" timedemo "$scene" --frames "$2" "${flags[@]}" >/dev/null 2>&1
  # The totals line: Ir Dr Dw I1mr D1mr D1mw ILmr DLmr DLmw.
  callgrind_annotate "$f" 2>/dev/null | awk '
    /PROGRAM TOTALS/ && !done {
      done = 1
      k = 0
      for (i = 1; i <= NF; i++) if ($i ~ /^[0-9,]+$/) { gsub(",", "", $i); v[++k] = $i }
      printf "%.0f %.0f %.0f %.0f\n", v[1], v[5] + v[6], v[8] + v[9], v[8]
    }'
}
for bin in "${bins[@]}"; do
  read -r a1 a2 a3 a4 < <(count "$bin" 1)
  read -r b1 b2 b3 b4 < <(count "$bin" $((frames + 1)))
  awk -v b="$bin" -v n="$frames" -v a1="$a1" -v a2="$a2" -v a3="$a3" -v a4="$a4" \
    -v b1="$b1" -v b2="$b2" -v b3="$b3" -v b4="$b4" \
    'BEGIN { printf "%-40s %14.0f %12.0f %12.0f %12.0f\n", b, (b1 - a1) / n, (b2 - a2) / n, (b3 - a3) / n, (b4 - a4) / n }'
done
[ -n "${KEEP:-}" ] || rm -rf "$out"
