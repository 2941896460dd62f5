#!/usr/bin/env bash
# Runs every test of the workspace, after installing what the tests need:
#   - Debian packages: python3-venv (the robot peers' virtualenv), rt-tests (cyclictest, for the
#     latency comparison), strace (the no-syscall checks of the port hot path), iproute2 (network
#     namespaces for the remote-port tests), opencv-data (OpenCV's Haar cascades, data only, for
#     the face detector), and what the PREEMPT_RT guest needs (qemu-system-x86,
#     busybox-static, can-utils, cpio, xz-utils: SocketCAN is tested in a qemu guest booting
#     Debian's RT kernel, see scripts/rt-guest.sh);
#   - a Python virtualenv in .venv with the robot peers the tests talk to (python-can,
#     python-canopen, pyserial, pycreate2) and scikit-image, whose bundled photographs the
#     face detector is tested on (see scripts/requirements.txt).
# Safe to run again: it installs only what is missing.
set -euo pipefail
cd "$(dirname "$0")/.."

APT_PACKAGES=(python3-venv python3-pip rt-tests strace iproute2 opencv-data
              qemu-system-x86 busybox-static can-utils cpio xz-utils)

missing=()
for p in "${APT_PACKAGES[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
    echo "scripts/test.sh: installing ${missing[*]}"
    SUDO=""
    [ "$(id -u)" -eq 0 ] || SUDO="sudo"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

if [ ! -x .venv/bin/python ]; then
    echo "scripts/test.sh: creating .venv"
    python3 -m venv .venv
fi
if ! .venv/bin/python -c "import can, canopen, serial, pycreate2, odrive_can, skimage" 2>/dev/null; then
    .venv/bin/pip install -q -r scripts/requirements.txt
fi
export OPROS_PY="$PWD/.venv/bin/python"
# Boot the PREEMPT_RT guest for the SocketCAN test (about 20 s once its kernel is cached).
export OPROS_RT_GUEST="${OPROS_RT_GUEST:-1}"

# `scripts/test.sh --under-load`: the realtime and multi-process tests (executors, ports, the
# engine and CLI, the robot peers) while `stress-ng --cpu 2` keeps both cores busy, built first
# without the hog; the tests must hold on a busy machine (they wait for states, not times).
if [ "${1:-}" = "--under-load" ]; then
    shift
    if ! command -v stress-ng >/dev/null; then
        SUDO=""
        [ "$(id -u)" -eq 0 ] || SUDO="sudo"
        $SUDO apt-get install -y -qq --no-install-recommends stress-ng
    fi
    loaded=(-p opros-rt-executor --test executor -p opros-shm-ports --test ports
            -p opros --test cli -p opros-cris-sim --test sim)
    cargo test --locked --no-run "${loaded[@]}"
    stress-ng --cpu "$(nproc)" --timeout 3600s --quiet &
    hog=$!
    trap 'kill $hog 2>/dev/null || true' EXIT
    echo "scripts/test.sh: under load (stress-ng --cpu $(nproc), pid $hog)"
    cargo test --locked --no-fail-fast "${loaded[@]}" "$@"
    exit $?
fi

# Every step runs even when an earlier one fails (and `cargo test --no-fail-fast` runs every test
# binary even when one fails); the failures are listed at the end and make the exit status 1.
failed=()
step() {
    local name="$1"; shift
    local t0=$SECONDS
    echo "scripts/test.sh: == $name"
    if ! "$@"; then
        failed+=("$name")
    fi
    echo "scripts/test.sh: == $name: $((SECONDS - t0)) s"
}

# The layout rules of ARCHITECTURE.md: file and function sizes, no import cycle between modules.
step "layout check" python3 scripts/layout-check.py

step "workspace tests" cargo test --workspace --locked --no-fail-fast "$@"

# A single-host build: shm-ports and the root package without the `remote` feature (no Zenoh, no
# tokio in their tree), and tested; only the crates whose features change are rebuilt.
single_host_tree() {
    for tree in opros-shm-ports opros; do
        if cargo tree -p "$tree" --no-default-features --locked | grep -E 'tokio|zenoh'; then
            echo "scripts/test.sh: $tree without the remote feature still depends on the above" >&2
            return 1
        fi
    done
}
step "single-host dependency tree" single_host_tree
step "single-host shm-ports unit tests" \
    cargo test -p opros-shm-ports --no-default-features --locked --no-fail-fast --lib "$@"
# What differs without `remote`: a Zenoh connection refused at startup, and the engines of one
# host end to end (the rest of the CLI suite is the same code and ran above).
step "single-host opros tests" \
    cargo test -p opros --no-default-features --locked --no-fail-fast --test cli -- routes:: run::

# The slot handoff protocol under loom (every interleaving within the preemption bound); it
# needs `--cfg loom`, hence its own target directory.
loom() {
    RUSTFLAGS="--cfg loom" CARGO_TARGET_DIR=target/loom \
        cargo test -p opros-rt-executor --test loom --release --locked
}
step "loom" loom

# Every fuzz target for a bounded time from its committed seeds (nightly toolchain, cargo-fuzz;
# a crash is a failure and leaves its input in <crate>/fuzz/artifacts/).
step "fuzz (5 s per target)" scripts/fuzz.sh --seconds 5

# The soak under kill -9, short (the 20-engine, 2-minute form took 299 s in a clean-clone CI run,
# start and stop included): 8 engines at 1 kHz, a random one SIGKILLed every 20 s; fails
# unless every kill was followed by a restart and every node reported (the timing goals are in
# its report, not asserted here).
step "soak (8 engines, 1 minute)" scripts/soak.sh --minutes 1 --nodes 8 --kill-every 20

if [ ${#failed[@]} -gt 0 ]; then
    echo "scripts/test.sh: FAILED: ${failed[*]}" >&2
    echo "scripts/test.sh: (cargo's own summary of each failed step, 'failures:', is above it)" >&2
    exit 1
fi
echo "scripts/test.sh: every step passed"
