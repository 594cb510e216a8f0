#!/usr/bin/env bash
# The README's performance tables, measured in one run: timedemo medians (ms/frame) of each
# scene with and without morphing, and of bench-1000 with each skip switched off.
# Usage: benches/timedemo.sh [FRAMES] [REPEATS]   (defaults 30 and 5; run from the repository root)
# Each figure is the median of REPEATS timedemo medians, and the runs of one figure are spread
# over the whole script (one pass over every configuration, in a shuffled order of its own,
# then the next pass): these machines are shared, and a burst of other work then moves one
# run of a figure, not all.
set -euo pipefail
frames=${1:-30}
repeats=${2:-5}
cargo build --release --quiet
bin=target/release/spritewalk

# bench-1000 plus 10,000 statues behind the camera (which looks along -z from the origin), and
# bench-1000's panorama and ground with no sprite at all (the frame's floor).
behind=target/bench-behind.toml
sed "s#\.\./#$PWD/assets/#" assets/scenes/bench-1000.toml > "$behind"
printf '\n[[grove]]\nasset = "%s/assets/sprites/statue"\ncount = 10000\narea = [-60.0, 5.0, 60.0, 120.0]\nseed = 3\nscale = [0.9, 0.9]\n' "$PWD" >> "$behind"
empty=target/bench-empty.toml
sed -e "s#\.\./#$PWD/assets/#" -e '/^\[\[sprite\]\]/,$d' assets/scenes/bench-1000.toml > "$empty"

# Configurations: key, threads ("-" for rayon's default: one a core), then the timedemo arguments.
# Every pass runs them in an order of its own (a shuffle seeded by the pass number, so the
# same for every run of the script), after an untimed warm-up run: a run's place in a pass
# moved its figure by up to 22% (the twenty-fifth session: runs early in a pass and a run
# straight after one that made and freed a gigabyte of morphs measured slower, for reasons
# not pinned down, so that with a fixed order a skip switched off could look faster than
# all skips on); shuffled, that bias falls on different configurations in each pass, and
# the median of the passes leaves it out.
configs=()
add() { configs+=("$*"); }
# The nearest view: the scenes, each skip switched off, the frame's floor, one thread.
for s in default forest bench-1000; do
  add "$s-nearest" - "assets/scenes/$s.toml" --no-morph
done
add occl - assets/scenes/bench-1000.toml --no-morph --no-occlusion
add hidden - assets/scenes/bench-1000.toml --no-morph --no-hidden-skip
add mips - assets/scenes/bench-1000.toml --no-morph --no-mips
add behind - "$behind" --no-morph
add nocull - "$behind" --no-morph --no-cull
add empty - "$empty"
add one 1 assets/scenes/bench-1000.toml --no-morph
# The skips that are always on, switched off one by one.
for s in bench-1000 forest; do
  add "$s-mapcache" - "assets/scenes/$s.toml" --no-morph --no-map-cache
  add "$s-spans" - "assets/scenes/$s.toml" --no-morph --no-spans
  add "$s-lightcull" - "assets/scenes/$s.toml" --no-morph --no-light-cull
  add "$s-hoist" - "assets/scenes/$s.toml" --no-morph --no-hoist
  add "$s-avx2" - "assets/scenes/$s.toml" --no-morph --no-avx2
done
for s in default forest bench-1000; do
  add "$s-orbit-nearest" - "assets/scenes/$s.toml" --path orbit --no-morph
done
# The sway with morphs kept between frames, and the morph skips and hidden-skip thresholds.
for s in default forest bench-1000; do
  add "$s-morph" - "assets/scenes/$s.toml"
done
for s in bench-1000 forest; do
  add "$s-morph-noskips" - "assets/scenes/$s.toml" --no-morph-skips
  add "$s-morph-min0" - "assets/scenes/$s.toml" --hidden-min-texels 0
  add "$s-morph-min16k" - "assets/scenes/$s.toml" --hidden-min-texels 16384
  add "$s-morph-nohidden" - "assets/scenes/$s.toml" --no-hidden-skip
done
# Every morph fresh: morphing every frame anew, and the orbit (every sprite turns by a few yaw
# steps a frame, so nearly every morph is fresh).
for s in default forest bench-1000; do
  add "$s-anew" - "assets/scenes/$s.toml" --no-morph-cache
done
for s in bench-1000 forest; do
  add "$s-anew-noskips" - "assets/scenes/$s.toml" --no-morph-cache --no-morph-skips
done
add stress-anew - assets/scenes/stress.toml --no-morph-cache
for s in bench-1000 forest stress; do
  add "$s-anew-nohidden" - "assets/scenes/$s.toml" --no-morph-cache --no-hidden-skip
done
for s in default forest bench-1000; do
  add "$s-orbit" - "assets/scenes/$s.toml" --path orbit
done
# The walkthrough's morph budget, on both paths (the other rows make every morph a frame needs
# in that frame: the timedemo's default).
for s in default forest bench-1000; do
  add "$s-budget" - "assets/scenes/$s.toml" --morph-budget 262144
  add "$s-orbit-budget" - "assets/scenes/$s.toml" --path orbit --morph-budget 262144
done

# Every run's "median p95 drawn hidden culled views", by key, one line per pass.
declare -A runs
for pass in $(seq "$repeats"); do
  "$bin" timedemo assets/scenes/bench-1000.toml --frames 10 --no-morph >/dev/null 2>&1
  mapfile -t order < <(printf '%s\n' "${configs[@]}" | shuf --random-source=<(yes "$pass"))
  for c in "${order[@]}"; do
    read -r key threads args <<< "$c"
    # shellcheck disable=SC2086
    if [ "$threads" = - ]; then
      out=$("$bin" timedemo $args --frames "$frames" --json 2>/dev/null)
    else
      out=$(RAYON_NUM_THREADS=$threads "$bin" timedemo $args --frames "$frames" --json 2>/dev/null)
    fi
    line=$(sed -E 's/.*"median_ms": ([0-9.]+).*"p95_ms": ([0-9.]+).*"drawn": ([0-9]+), "hidden": ([0-9]+), "culled": ([0-9]+).*"views": ([0-9.]+).*/\1 \2 \3 \4 \5 \6/' <<< "$out")
    runs[$key]+="$line"$'\n'
  done
  echo "pass $pass of $repeats done" >&2
done
# The median over the passes of field $2 (1 median, 2 p95, 3 drawn, 4 hidden, 5 culled, 6 the
# views stage's median) of key $1.
med() {
  printf '%s' "${runs[$1]}" | awk -v f="$2" 'NF { v[++n] = $f } END {
    for (i = 1; i <= n; i++) for (j = i + 1; j <= n; j++) if (v[j] < v[i]) { t = v[i]; v[i] = v[j]; v[j] = t }
    print (n % 2) ? v[(n + 1) / 2] : (v[n / 2] + v[n / 2 + 1]) / 2 }'
}
ratio() { awk -v a="$1" -v b="$2" 'BEGIN { printf "%.2f×", a / b }'; }

echo "machine: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), load $(cut -d' ' -f1 /proc/loadavg)"
echo "each figure: the median of $repeats timedemo medians of $frames frames"
echo
echo "| scene | drawn / hidden / culled | ms morphing (median / p95) | ms morphing every frame anew (--no-morph-cache) | ms nearest (--no-morph) | fps nearest |"
echo "|---|---|---|---|---|---|"
for s in default forest bench-1000; do
  n=$(med "$s-nearest" 1)
  echo "| $s | $(med "$s-morph" 3) / $(med "$s-morph" 4) / $(med "$s-morph" 5) | $(med "$s-morph" 1) / $(med "$s-morph" 2) | $(med "$s-anew" 1) | $n | $(awk -v n="$n" 'BEGIN { printf "%.0f", 1000 / n }') |"
done

echo
echo "| orbit (--path orbit) | ms morphing (median / p95) | views and morphs stage (median ms) | ms nearest (--no-morph) | morphing / nearest |"
echo "|---|---|---|---|---|"
for s in default forest bench-1000; do
  m=$(med "$s-orbit" 1)
  n=$(med "$s-orbit-nearest" 1)
  echo "| $s | $m / $(med "$s-orbit" 2) | $(med "$s-orbit" 6) | $n | $(ratio "$m" "$n") |"
done

echo
echo "| the walkthrough's morph budget (--morph-budget 262144) | sway: ms (median / p95) | every morph made (--no-morph-budget) | orbit: ms (median / p95) | every morph made |"
echo "|---|---|---|---|---|"
for s in default forest bench-1000; do
  echo "| $s | $(med "$s-budget" 1) / $(med "$s-budget" 2) | $(med "$s-morph" 1) / $(med "$s-morph" 2) | $(med "$s-orbit-budget" 1) / $(med "$s-orbit-budget" 2) | $(med "$s-orbit" 1) / $(med "$s-orbit" 2) |"
done

base=$(med bench-1000-nearest 1)
row() { local t; t=$(med "$2" 1); echo "| $1 | $t | $(ratio "$t" "$base") |"; }
echo
echo "| bench-1000, nearest view | ms/frame | vs all skips on |"
echo "|---|---|---|"
echo "| all skips on | $base | 1.00× |"
row "--no-occlusion" occl
row "--no-hidden-skip" hidden
row "--no-mips" mips
row "10,000 more sprites behind the camera" behind
row "the same with --no-cull" nocull
row "no sprite at all (background and packing only)" empty
row "1 thread instead of 2 (RAYON_NUM_THREADS=1)" one

echo
echo "| switched off (nearest view) | bench-1000 ms/frame | vs all skips on | forest ms/frame | vs all skips on |"
echo "|---|---|---|---|---|"
fb=$(med forest-nearest 1)
for sw in "mapcache --no-map-cache" "spans --no-spans" "lightcull --no-light-cull" "hoist --no-hoist" "avx2 --no-avx2"; do
  read -r k flag <<< "$sw"
  b1=$(med "bench-1000-$k" 1)
  f1=$(med "forest-$k" 1)
  echo "| $flag | $b1 | $(ratio "$b1" "$base") | $f1 | $(ratio "$f1" "$fb") |"
done

echo
echo "| --no-morph-skips (morph sprites under 24 px and yaws next to a reference view too) | ms/frame | vs the skips on |"
echo "|---|---|---|"
for s in bench-1000 forest; do
  for m in morph anew; do
    a=$(med "$s-$m" 1)
    b=$(med "$s-$m-noskips" 1)
    echo "| $s, $([ "$m" = morph ] && echo "morphs kept (the sway)" || echo "morphing every frame anew") | $b | $(ratio "$b" "$a") |"
  done
done

echo
echo "| morphing every frame anew (--no-morph-cache) | ms/frame | --no-hidden-skip | gain of the hidden skip |"
echo "|---|---|---|---|"
for s in bench-1000 forest stress; do
  a=$(med "$s-anew" 1)
  b=$(med "$s-anew-nohidden" 1)
  echo "| $s | $a | $b | $(ratio "$b" "$a") |"
done

echo
echo "| the hidden skip, morphs kept between frames | ms/frame (median) | views and morphs stage (median ms) |"
echo "|---|---|---|"
for s in bench-1000 forest; do
  echo "| $s (tests fresh morphs of 65,536 texels or more) | $(med "$s-morph" 1) | $(med "$s-morph" 6) |"
  echo "| $s --hidden-min-texels 0 (tests every fresh morph) | $(med "$s-morph-min0" 1) | $(med "$s-morph-min0" 6) |"
  echo "| $s --hidden-min-texels 16384 | $(med "$s-morph-min16k" 1) | $(med "$s-morph-min16k" 6) |"
  echo "| $s --no-hidden-skip | $(med "$s-morph-nohidden" 1) | $(med "$s-morph-nohidden" 6) |"
done
