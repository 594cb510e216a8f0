#!/usr/bin/env bash
# Two builds timed against each other by alternating runs of `spritewalk timedemo --json`
# (old, new, old, new, ...): on a shared machine whose speed drifts, both are then measured
# under the same drift, and the ratio is what to quote.
#
# Usage: benches/ab.sh OLD_BINARY NEW_BINARY ROUNDS SCENE [timedemo flags...]
#   THREADS   RAYON_NUM_THREADS of every run (default 1: then the stages add up to the frame)
#   FRAMES    frames a run (default 30)
# Example: cp target/release/spritewalk /tmp/old; (change, cargo build --release);
#          benches/ab.sh /tmp/old target/release/spritewalk 5 assets/scenes/forest.toml --no-morph
#
# Prints, for each build, the frame, its p95 and every stage (the medians each run prints) as
# "median/minimum" over the rounds, then the ratios of the frame medians and of the p95s,
# new over old.
set -euo pipefail
[ $# -ge 4 ] || { sed -n '2,13p' "$0"; exit 2; }
old=$1 new=$2 rounds=$3 scene=$4
shift 4
threads=${THREADS:-1} frames=${FRAMES:-30}
for i in $(seq "$rounds"); do
  for build in old new; do
    bin=$old
    [ "$build" = new ] && bin=$new
    json=$(RAYON_NUM_THREADS=$threads "$bin" timedemo "$scene" --frames "$frames" --json "$@" 2>/dev/null)
    # "old frame 12.3 setup 0.1 views 0.0 strips 12.1 clear 0.2 sprites 6.5 ..."
    stages=$(sed -E 's/.*"stages_ms": \{([^}]*)\}.*/\1/; s/[",:]//g' <<< "$json")
    echo "$build frame $(sed -E 's/.*"median_ms": ([0-9.]+).*/\1/' <<< "$json") p95 $(sed -E 's/.*"p95_ms": ([0-9.]+).*/\1/' <<< "$json") $stages"
  done
  echo "round $i of $rounds done" >&2
done | awk '
  { for (k = 2; k < NF; k += 2) { key = $1 SUBSEP $k; v[key, ++n[key]] = $(k + 1); if (!($k in seen)) { seen[$k] = 1; names[++m] = $k } } }
  function med(key,   i, j, t, c) {
    c = n[key]
    for (i = 1; i <= c; i++) a[i] = v[key, i]
    for (i = 1; i <= c; i++) for (j = i + 1; j <= c; j++) if (a[j] < a[i]) { t = a[i]; a[i] = a[j]; a[j] = t }
    lo = a[1]
    return (c % 2) ? a[(c + 1) / 2] : (a[c / 2] + a[c / 2 + 1]) / 2
  }
  END {
    for (b = 1; b <= 2; b++) {
      build = b == 1 ? "old" : "new"; line = build
      for (i = 1; i <= m; i++) { x = med(build SUBSEP names[i]); line = line sprintf("  %s %.2f/%.2f", names[i], x, lo) }
      print line
    }
    printf "frame median, new/old: %.3f\n", med("new" SUBSEP "frame") / med("old" SUBSEP "frame")
    printf "p95 frame (median over the rounds), new/old: %.3f\n", med("new" SUBSEP "p95") / med("old" SUBSEP "p95")
  }'
