#!/usr/bin/env bash
# The project's test command: installs what the tests need on a fresh Debian machine (apt, pip),
# then format and lint checks, the whole workspace test suite, the documentation's commands, the
# paper reproduction run, bounded
# fuzzing of every cargo-fuzz target (skip it with --no-fuzz), and the VM stage with a real vcan0
# (skip it with --no-vm).
#
# Usage: scripts/test.sh [--no-vm] [--no-install] [--no-fuzz]
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

vm=1
install=1
fuzz=1
for arg in "$@"; do
    case "$arg" in
        --no-vm) vm=0 ;;
        --no-install) install=0 ;;
        --no-fuzz) fuzz=0 ;;
        *) echo "scripts/test.sh: unknown argument '$arg' (use --no-vm, --no-install, --no-fuzz)" >&2; exit 2 ;;
    esac
done

step() { printf '\n=== %s (%s)\n' "$*" "$(date -u +%H:%M:%S)"; }

if [ "$install" -eq 1 ]; then
    step "installing test dependencies"
    if command -v apt-get >/dev/null 2>&1; then
        apt_packages="can-utils chromium"
        [ "$vm" -eq 0 ] || apt_packages="$apt_packages $(grep -v '^#' tests/vm/apt-packages.txt | tr '\n' ' ')"
        missing=""
        for p in $apt_packages; do
            dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "ok installed" || missing="$missing $p"
        done
        if [ -n "$missing" ]; then
            export DEBIAN_FRONTEND=noninteractive
            apt-get update -qq
            # shellcheck disable=SC2086
            apt-get install -y -qq --no-install-recommends $missing
        fi
    fi
    python3 -m pip install -q --disable-pip-version-check cantools mcap mcap-ros2-support canopen 2>&1 \
        | grep -v "Running pip as the 'root' user" || true
fi

step "cargo fmt --check"
cargo fmt --all -- --check

step "cargo clippy -D warnings"
cargo clippy --workspace --all-targets -- -D warnings

step "cargo test"
cargo test --workspace

step "live views: web dashboard (npm ci, reproducible build, headless Chromium against a running bench), Foxglove client"
# the committed dist/ (embedded in the daemon) must be what a fresh build from the lockfile makes
web_dist_before="$(mktemp -d)"
cp -r dashboards/web/dist "$web_dist_before/dist"
(cd dashboards/web && npm ci --no-audit --no-fund && npm run build)
diff -r "$web_dist_before/dist" dashboards/web/dist \
    || { echo "dashboards/web/dist differs from a fresh build: rebuild and commit it" >&2; exit 1; }
rm -rf "$web_dist_before"
cargo test -p daemon --test live_browser -- --ignored --nocapture
# the page on a run of two axes (the hub fed as the bridge does, no bench)
cargo test -p daemon --test live_page_axes -- --ignored --nocapture
# the Foxglove live view, checked with Foxglove's own client library (@foxglove/ws-protocol, npm)
cargo test -p daemon --test foxglove_live -- --ignored --nocapture

step "documentation: every sh block of every Markdown file runs as written (tests/tests/doc_commands.rs)"
# the marked ones (slow, vcan, can0, root, bench, needs=PROG) are skipped with the reason printed
cargo test -p tests --test doc_commands -- --ignored --nocapture

step "paper reproduction (offline, all cases and controllers, 10 kHz)"
cargo run --release -q -p cli --bin spoolbench -- sim --case all --controller all \
    --rate 10000 --format table

step "test plans: acceptance, faults and characterise (must pass), the paper's (must run: its verdicts are information)"
# bench steps start the core and the emulator from beside the spoolbench binary
cargo build --release -q -p daemon -p rt-core -p plant-emulator -p cli --bins
cargo run --release -q -p cli --bin spoolbench -- test tests/plans/acceptance.toml \
    --junit target/junit-acceptance.xml --log-dir target/test-plans --html-dir target/test-plans
cargo run --release -q -p cli --bin spoolbench -- test tests/plans/faults.toml \
    --junit target/junit-faults.xml --log-dir target/test-plans --html-dir target/test-plans
# the data-sheet tests (step and frequency response, hysteresis, threshold), offline and one on
# the bench (issue 14)
cargo run --release -q -p cli --bin spoolbench -- test tests/plans/characterise.toml \
    --junit target/junit-characterise.xml --log-dir target/test-plans --html-dir target/test-plans
rc=0
cargo run --release -q -p cli --bin spoolbench -- test tests/plans/paper.toml \
    --junit target/junit-paper.xml || rc=$?
# exit 1 = some of the paper's bounds are not met (expected); 2 or 3 = the plan could not run
[ "$rc" -le 1 ] || { echo "tests/plans/paper.toml did not run (exit $rc)" >&2; exit 1; }

if [ "$fuzz" -eq 1 ]; then
    step "fuzzing: every cargo-fuzz target for 20 s from its committed seeds (skip: --no-fuzz)"
    fuzz/ci.sh
fi

if [ "$vm" -eq 1 ]; then
    step "VM stage: real vcan0 in qemu"
    tests/vm/ci.sh
fi
step "all tests passed"
