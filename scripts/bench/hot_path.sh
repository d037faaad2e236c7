#!/usr/bin/env bash
# Blocking vs spin-then-block waits on the hot path (issue 12), with the hop stamps of
# `daemon/examples/round_trip.rs`: 1 kHz and 10 kHz, idle and under `stress-ng --cpu 2`, RUNS
# times each; prints one markdown table (round trip at the emulator, bench software, missed /
# late / overruns, the CPU each process uses, how the waits ended). Spinning takes CPU from
# everything else on the machine: run it on a machine nobody else is using at the time.
# Usage: scripts/bench/hot_path.sh [SECONDS=10]
#   env RUNS=1, CORE_SPIN_US=300, DAEMON_SPIN_US=50, RATES="1000 10000", SKIP_BUILD=1
# Raw outputs in target/bench-results/hot_path/.
set -euo pipefail
cd "$(dirname "$0")/../.."
SECS=${1:-10}
RUNS=${RUNS:-1}
CORE_SPIN_US=${CORE_SPIN_US:-300}
DAEMON_SPIN_US=${DAEMON_SPIN_US:-50}
RATES=${RATES:-"1000 10000"}
OUT=target/bench-results/hot_path
mkdir -p "$OUT"
if [[ ${SKIP_BUILD:-0} != 1 ]]; then
  cargo build --release -q -p daemon -p rt-core -p plant-emulator -p cli --bins
  cargo build --release -q -p daemon --example round_trip
fi
BIN=target/release/examples/round_trip
TMP=$(mktemp -d)
STRESS=
cleanup() { [[ -n $STRESS ]] && kill "$STRESS" 2>/dev/null; rm -rf "$TMP"; }
trap cleanup EXIT

echo "# hot_path.sh $(date -u +%FT%TZ) $(uname -sr), $(nproc) CPUs, ${SECS} s a run, RUNS=$RUNS," \
  "spin budgets: core ${CORE_SPIN_US} us, daemon ${DAEMON_SPIN_US} us"
echo
echo "| waits | rate | load (loadavg at start) | cycles logged / expected | missed | late | overruns | round trip p50 / p99 us | software p50 / p99 us | CPU % daemon / core / emulator | core spun / blocked | daemon spun / blocked |"
echo "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
for load in idle stress; do
  if [[ $load == stress ]]; then
    stress-ng --cpu 2 --quiet >/dev/null 2>&1 &
    STRESS=$!
    sleep 2
  fi
  for rate in $RATES; do
    for mode in blocking spin; do
      if [[ $mode == blocking ]]; then c=0 d=0; else c=$CORE_SPIN_US d=$DAEMON_SPIN_US; fi
      for i in $(seq "$RUNS"); do
        la=$(cut -d' ' -f1 /proc/loadavg)
        f="$OUT/$load-$rate-$mode-$i.txt"
        "$BIN" run --rate-hz "$rate" --duration-s "$SECS" --core-spin-us "$c" \
          --daemon-spin-us "$d" --log-dir "$TMP/$load-$rate-$mode-$i" >"$f" 2>&1 || true
        line=$(grep '^# summary:' "$f" || echo "# summary: failed (see $f)")
        v() { sed -n "s/.* $1=\\(\"[^\"]*\"\\|[^ ]*\\).*/\\1/p" <<<"$line" | tr -d '"'; }
        rt=$(v rt_p50_p99); sw=$(v sw_p50_p99)
        echo "| $mode ($c / $d us) | $rate | $load ($la) | $(v logged) / $(v expected) | $(v missed) | $(v late) | $(v overruns) | ${rt/ / \/ } | ${sw/ / \/ } | $(v cpu_daemon) / $(v cpu_core) / $(v cpu_emulator) | $(v core_spun) / $(v core_blocked) | $(v daemon_spun) / $(v daemon_blocked) |"
      done
    done
  done
  if [[ -n $STRESS ]]; then kill "$STRESS" 2>/dev/null || true; wait "$STRESS" 2>/dev/null || true; STRESS=; fi
done
