#!/usr/bin/env bash
# Runs every fuzz target of the workspace for a bounded time, from its committed seed corpus:
#   profiles/fuzz: parse (the OPRoS XML reader); cris/fuzz: slcan_parser, stream_parser.
#
#   scripts/fuzz.sh [--seconds N]     (N per target, default 60)
#
# Needs a nightly toolchain (`cargo +nightly`; libFuzzer's coverage instrumentation is
# nightly-only) and cargo-fuzz, which it installs from crates.io when missing. Targets are built
# with debug assertions (an arithmetic overflow is a crash) and without a sanitizer: the parsers
# fuzzed are safe Rust, so AddressSanitizer would only slow the build and the runs. Each target
# starts from its seeds (`<crate>/fuzz/seeds/<target>/`, real inputs: the OPRoS sample profiles,
# slcan adapter lines, Create 2 stream frames; `cris/fuzz/make_seeds.py` wrote the cris ones)
# and writes what it discovers to `<crate>/fuzz/corpus/<target>/` (ignored by git, kept between
# runs). A crash leaves its input in `<crate>/fuzz/artifacts/<target>/`, is listed at the end
# and makes the exit status 1: it is a parser bug, to fix with a regression test.
#
# A missing prerequisite (no nightly toolchain, cargo-fuzz cannot be installed) is a failure
# under CI=true; elsewhere the script says so and exits 0.
set -uo pipefail
cd "$(dirname "$0")/.."

seconds=60
while [ $# -gt 0 ]; do
    case "$1" in
        --seconds) seconds="$2"; shift 2 ;;
        *) echo "usage: scripts/fuzz.sh [--seconds N]" >&2; exit 2 ;;
    esac
done

missing() {
    if [ "${CI:-}" = "true" ]; then
        echo "scripts/fuzz.sh: CI=true and a prerequisite is missing: $1" >&2
        exit 1
    fi
    echo "scripts/fuzz.sh: SKIPPED, a prerequisite is missing: $1 (CI=true makes this a failure)" >&2
    exit 0
}

cargo +nightly --version >/dev/null 2>&1 || missing "a nightly toolchain (cargo +nightly)"
if ! cargo +nightly fuzz --version >/dev/null 2>&1; then
    echo "scripts/fuzz.sh: installing cargo-fuzz"
    cargo install cargo-fuzz --locked --quiet || missing "cargo-fuzz (cargo install cargo-fuzz failed)"
fi

TARGETS=(profiles/fuzz:parse cris/fuzz:slcan_parser cris/fuzz:stream_parser)
# One target directory for both fuzz packages (under the workspace's ignored target/): libFuzzer
# and the crates they share are built once, and kept between runs.
target_dir="$PWD/target/fuzz"
failed=()
for t in "${TARGETS[@]}"; do
    dir="${t%%:*}"
    name="${t##*:}"
    echo "scripts/fuzz.sh: == $dir $name (${seconds} s)"
    mkdir -p "$dir/corpus/$name"
    if ! (cd "$dir" && cargo +nightly fuzz build --sanitizer none --debug-assertions \
            --target-dir "$target_dir" "$name"); then
        failed+=("$name (build)")
        continue
    fi
    # -max_total_time bounds the run; the seeds directory is read, the corpus directory grows.
    if ! (cd "$dir" && cargo +nightly fuzz run --sanitizer none --debug-assertions \
            --target-dir "$target_dir" "$name" \
            "corpus/$name" "seeds/$name" -- -max_total_time="$seconds" -print_final_stats=1 \
            2>&1 | { grep -Ev '^#[0-9]+\s+(NEW|REDUCE|pulse)' || true; }); then
        failed+=("$name")
        ls "$dir/artifacts/$name" 2>/dev/null | sed "s|^|scripts/fuzz.sh: crash input $dir/artifacts/$name/|" >&2
    fi
done

if [ ${#failed[@]} -gt 0 ]; then
    echo "scripts/fuzz.sh: FAILED: ${failed[*]}" >&2
    exit 1
fi
echo "scripts/fuzz.sh: every target ran ${seconds} s without a crash"
