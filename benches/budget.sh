#!/usr/bin/env bash
# The morph budget's run time against its error: for each scene and camera path, timedemos at
# several budgets, with every morph made (`--no-morph-budget`) and with the nearest views
# (`--no-morph`), and each one's error (`--error`: its frames against the exact ones of the
# same cameras, drawn untimed by a second renderer). Two threads unless THREADS says otherwise.
#
# Usage: benches/budget.sh [FRAMES] [ROUNDS] [SCENE...]   (defaults 60, 2, and default, forest,
#                                                          bench-1000; run from the repository root)
# Each configuration is timed ROUNDS times without `--error`, the rounds alternating over the
# configurations, and each time is the median over the rounds. The error comes from one more
# run with `--error`, whose times are not used: the second renderer's frames between the
# timed ones evict the caches. The error is counted, not timed, and the same on every run.
# Prints one Markdown table row per scene, path and configuration: ms per frame (median, p95,
# max), stand-ins a frame, and the RMSE of a frame against the exact one in 8-bit steps (mean
# over the frames, worst frame) and the largest channel difference.
set -euo pipefail
frames=${1:-60}
rounds=${2:-2}
shift $(( $# < 2 ? $# : 2 ))
scenes=("$@")
[ ${#scenes[@]} -gt 0 ] || scenes=(default forest bench-1000)
cargo build --release --quiet
bin=target/release/spritewalk
configs=("--morph-budget 65536" "--morph-budget 131072" "--morph-budget 262144" "--no-morph-budget" "--no-morph")
for r in $(seq 0 "$rounds"); do
  # Round 0 measures the error; rounds 1..ROUNDS the time.
  error=""
  [ "$r" = 0 ] && error=--error
  for s in "${scenes[@]}"; do
    for p in sway orbit; do
      for c in "${configs[@]}"; do
        # shellcheck disable=SC2086
        json=$(RAYON_NUM_THREADS=${THREADS:-2} "$bin" timedemo "assets/scenes/$s.toml" --frames "$frames" \
          --path "$p" --json $error $c 2>/dev/null)
        echo "$r|$s|$p|$c|$json"
      done
    done
  done
  echo "round $r of $rounds done (round 0: the error)" >&2
done | python3 -c '
import json, sys, statistics
runs, errors = {}, {}
order = []
for line in sys.stdin:
    r, s, p, c, j = line.rstrip("\n").split("|", 4)
    key = (s, p, c)
    if key not in errors:
        order.append(key)
    if r == "0":
        errors[key] = json.loads(j)
    else:
        runs.setdefault(key, []).append(json.loads(j))
print("| scene | path | configuration | ms median | p95 | max | stand-ins a frame | RMSE mean | RMSE worst | largest diff |")
print("|---|---|---|---|---|---|---|---|---|---|")
for key in order:
    rs = runs[key]
    med = lambda k: statistics.median(r[k] for r in rs)
    e, n = errors[key]["error"], rs[0]["frames"]
    times = [med(k) for k in ("median_ms", "p95_ms", "max_ms")]
    stand = rs[0]["stand_ins"] / n
    errs = (e["rmse_mean"], e["rmse_max"], e["max_diff"])
    print("| %s | %s | `%s` | %.1f | %.1f | %.1f | %.0f | %.2f | %.2f | %d |" % (key + tuple(times) + (stand,) + errs))
'
