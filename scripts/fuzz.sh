#!/usr/bin/env bash
# Run every cargo-fuzz target (fuzz/, docs/FUZZING.md) for SECONDS each
# (default 60), one after another, on its committed corpus; print a table
# of target / executions / crashes and exit 1 if any target crashed.
#
#   scripts/fuzz.sh [SECONDS]
#
# One libFuzzer job at a time, niced (the machine is shared). A crash is
# written to fuzz/artifacts/<target>/ (crash-*, timeout-*, oom-*); replay it
# with `cargo +nightly fuzz run -s none <target> <file>` and turn it into a
# test in tests/fuzz_regressions.rs. New corpus entries land in
# fuzz/corpus/<target>/: minimise before committing (docs/FUZZING.md).
# FUZZ_TARGETS="a b" runs only those; FUZZ_ARGS adds libFuzzer flags.
set -euo pipefail

secs="${1:-60}"
if ! [[ "$secs" =~ ^[0-9]+$ ]] || [ "$secs" -eq 0 ]; then
    echo "usage: $0 [SECONDS]   (seconds per target, default 60)" >&2
    exit 2
fi
root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"

if ! cargo +nightly fuzz --version >/dev/null 2>&1; then
    echo "cargo-fuzz missing: cargo install cargo-fuzz" >&2
    cargo install cargo-fuzz
fi

# Safe Rust: no AddressSanitizer (it finds nothing a panic would not, at
# half the speed); release with debug assertions and overflow checks.
fuzz=(cargo +nightly fuzz)
build_flags=(--sanitizer none)
nice -n 10 "${fuzz[@]}" build "${build_flags[@]}"

targets="${FUZZ_TARGETS:-$("${fuzz[@]}" list)}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT

count_artifacts() {
    find "fuzz/artifacts/$1" -maxdepth 1 -type f \( -name 'crash-*' -o -name 'timeout-*' -o -name 'oom-*' -o -name 'leak-*' \) 2>/dev/null | wc -l
}

rows=()
failed=0
for t in $targets; do
    mkdir -p "fuzz/artifacts/$t" "fuzz/corpus/$t"
    before="$(count_artifacts "$t")"
    echo "== $t: ${secs} s" >&2
    # -jobs=1 runs the fuzzer in a child that logs to fuzz-0.log (in $work)
    rm -f "$work"/fuzz-*.log
    (
        cd "$work"
        # shellcheck disable=SC2086
        nice -n 10 "${fuzz[@]}" run --fuzz-dir "$root/fuzz" "${build_flags[@]}" "$t" -- \
            -max_total_time="$secs" -rss_limit_mb=1024 -jobs=1 -timeout=20 -print_final_stats=1 ${FUZZ_ARGS:-}
    ) >"$work/$t.out" 2>&1 || true
    log="$work/fuzz-0.log"
    [ -f "$log" ] || log="$work/$t.out"
    cp "$log" "fuzz/artifacts/$t/last-run.log"
    execs="$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | tail -1 | grep -o '[0-9]*$' || true)"
    if [ -z "$execs" ]; then
        execs="$(grep -o '^#[0-9]*' "$log" | tail -1 | tr -d '#' || true)"
    fi
    after="$(count_artifacts "$t")"
    crashes=$((after - before))
    if grep -q 'ERROR: libFuzzer\|panicked at\|==ERROR' "$log" && [ "$crashes" -eq 0 ]; then
        crashes=1 # a crash that left no artifact (see the log)
    fi
    [ "$crashes" -gt 0 ] && failed=1
    rows+=("$(printf '%-18s %12s %8s' "$t" "${execs:-?}" "$crashes")")
done

printf '\n%-18s %12s %8s\n' target executions crashes
for r in "${rows[@]}"; do
    echo "$r"
done
echo "(${secs} s per target; logs: fuzz/artifacts/<target>/last-run.log)"
exit "$failed"
