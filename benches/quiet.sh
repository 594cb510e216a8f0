#!/usr/bin/env bash
# Waits for a quiet spell of the host, then runs benches/timedemo.sh (the README's tables).
# These machines are shared: in a busy hour every frame takes up to 2x longer, and a table
# measured then says more about the neighbours than about the code. The empty frame (the
# background and the packing, no sprite) is the probe: a quiet hour's median is about 2.2 ms
# on two threads of the Zen 3 EPYC, a busy one's 2.9-7.
#
# Usage: benches/quiet.sh [FLOOR_MS] [TIMEOUT_MIN] [-- timedemo.sh args...]
#   e.g. benches/quiet.sh 2.4 90 -- 30 5
# Probes twice a minute; starts when two probes in a row are at most FLOOR_MS (default 2.4),
# gives up (exit 1) after TIMEOUT_MIN minutes (default 90). Prints the probe again after
# the run: a table whose closing probe is well above FLOOR_MS was disturbed on the way.
set -euo pipefail
floor=${1:-2.4}
timeout=${2:-90}
shift $(( $# < 2 ? $# : 2 ))
[ "${1:-}" = "--" ] && shift
cargo build --release --quiet
bin=target/release/spritewalk
empty=target/bench-empty.toml
sed -e "s#\.\./#$PWD/assets/#" -e '/^\[\[sprite\]\]/,$d' assets/scenes/bench-1000.toml > "$empty"
probe() { "$bin" timedemo "$empty" --frames 30 --json 2>/dev/null | sed -E 's/.*"median_ms": ([0-9.]+).*/\1/'; }
quiet() { awk -v a="$1" -v f="$floor" 'BEGIN { exit !(a <= f) }'; }
deadline=$(( $(date +%s) + timeout * 60 ))
while :; do
  a=$(probe)
  sleep 5
  b=$(probe)
  echo "$(date +%T) empty frame $a and $b ms (waiting for two at most $floor)" >&2
  if quiet "$a" && quiet "$b"; then
    break
  fi
  if [ "$(date +%s)" -ge "$deadline" ]; then
    echo "quiet.sh: no quiet spell within $timeout minutes" >&2
    exit 1
  fi
  sleep 25
done
benches/timedemo.sh "$@"
echo "empty frame after the run: $(probe) ms (before it: $a and $b)"
