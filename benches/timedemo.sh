#!/usr/bin/env bash
# The README's performance tables, measured in one run: timedemo medians (ms/frame) of each
# scene with and without morphing, and of bench-1000 with each skip switched off.
# Usage: benches/timedemo.sh [FRAMES]   (default 30; run from the repository root)
set -euo pipefail
frames=${1:-30}
cargo build --release --quiet
bin=target/release/spritewalk
median() { "$bin" timedemo "$@" --frames "$frames" --json 2>/dev/null | sed -E 's/.*"median_ms": ([0-9.]+).*"drawn": ([0-9]+), "hidden": ([0-9]+), "culled": ([0-9]+).*/\1 \2 \3 \4/'; }

echo "machine: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), load $(cut -d' ' -f1 /proc/loadavg)"
echo
p95() { "$bin" timedemo "$@" --frames "$frames" --json 2>/dev/null | sed -E 's/.*"p95_ms": ([0-9.]+).*/\1/'; }
echo "| scene | drawn / hidden / culled | ms morphing (median / p95) | ms morphing every frame anew (--no-morph-cache) | ms nearest (--no-morph) | fps nearest |"
echo "|---|---|---|---|---|---|"
for s in default forest bench-1000; do
  m=$(median "assets/scenes/$s.toml" | cut -d' ' -f1)
  mp=$(p95 "assets/scenes/$s.toml")
  a=$(median "assets/scenes/$s.toml" --no-morph-cache | cut -d' ' -f1)
  read -r n d h c < <(median "assets/scenes/$s.toml" --no-morph)
  fps=$(awk -v n="$n" 'BEGIN { printf "%.0f", 1000 / n }')
  echo "| $s | $d / $h / $c | $m / $mp | $a | $n | $fps |"
done

# bench-1000 plus 10,000 statues behind the camera (which looks along -z from the origin).
behind=target/bench-behind.toml
sed "s#\.\./#$PWD/assets/#" assets/scenes/bench-1000.toml > "$behind"
printf '\n[[grove]]\nasset = "%s/assets/sprites/statue"\ncount = 10000\narea = [-60.0, 5.0, 60.0, 120.0]\nseed = 3\nscale = [0.9, 0.9]\n' "$PWD" >> "$behind"

echo
echo "| bench-1000, nearest view | ms/frame | vs all skips on |"
echo "|---|---|---|"
read -r base _ _ _ < <(median assets/scenes/bench-1000.toml --no-morph)
row() {
  local name=$1; shift
  read -r t _ _ _ < <(median "$@")
  echo "| $name | $t | $(awk -v a="$t" -v b="$base" 'BEGIN { printf "%.2f×", a / b }') |"
}
echo "| all skips on | $base | 1.00× |"
row "--no-occlusion" assets/scenes/bench-1000.toml --no-morph --no-occlusion
row "--no-hidden-skip" assets/scenes/bench-1000.toml --no-morph --no-hidden-skip
row "--no-mips" assets/scenes/bench-1000.toml --no-morph --no-mips
row "10,000 more sprites behind the camera" "$behind" --no-morph
row "the same with --no-cull" "$behind" --no-morph --no-cull
# The floor: bench-1000's panorama and ground with no sprite (background and packing only).
empty=target/bench-empty.toml
sed -e "s#\.\./#$PWD/assets/#" -e '/^\[\[sprite\]\]/,$d' assets/scenes/bench-1000.toml > "$empty"
row "no sprite at all (background and packing only)" "$empty"
t1=$(RAYON_NUM_THREADS=1 median assets/scenes/bench-1000.toml --no-morph | cut -d' ' -f1)
echo "| 1 thread instead of 2 (RAYON_NUM_THREADS=1) | $t1 | $(awk -v a="$t1" -v b="$base" 'BEGIN { printf "%.2f×", a / b }') |"

echo
echo "| morphing | ms/frame | vs all skips on |"
echo "|---|---|---|"
for sc in bench-1000 forest stress; do
  read -r base _ _ _ < <(median "assets/scenes/$sc.toml" --no-morph-cache)
  echo "| $sc, --no-morph-cache, all other skips on | $base | 1.00× |"
  row "$sc, --no-morph-cache --no-hidden-skip" "assets/scenes/$sc.toml" --no-morph-cache --no-hidden-skip
done
