#!/bin/sh
# smoke.sh BUILD [SECONDS] - make check's run of the fuzz targets
# (README): for each BUILD/fuzz/fuzz_NAME, every file of its committed
# corpus tests/fuzz/corpus/NAME once, each in its own process (so that
# each failing reproducer is named, with how it failed), then SECONDS
# (FUZZ_SMOKE_SECONDS, default 10) of mutation from the files that passed,
# with a fixed seed.  One result per target; ends with "N passed, N
# failed".  Inputs that fail are left in BUILD/fuzz/smoke/NAME/.
set -u
BUILD=${1:-build}
SECONDS_=${2:-${FUZZ_SMOKE_SECONDS:-10}}
HERE=$(cd "$(dirname "$0")" && pwd)
SEED=20261215
OPTS="-timeout=10 -rss_limit_mb=2048 -malloc_limit_mb=1024 -max_len=4096"
export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
passed=0
failed=0

# what a libFuzzer log says went wrong
why() {
    if grep -q 'ALARM: working on the last Unit' "$1"; then echo timeout
    elif grep -q 'ERROR: LeakSanitizer' "$1"; then echo leak
    elif grep -q 'out-of-memory\|malloc limit' "$1"; then echo out-of-memory
    elif grep -q 'runtime error:' "$1"; then grep -m1 'runtime error:' "$1" | sed 's/^[^ ]* //'
    elif grep -q 'ERROR: AddressSanitizer' "$1"; then grep -m1 'ERROR: AddressSanitizer' "$1" | sed 's/.*AddressSanitizer: //'
    elif grep -q '^fuzz: ' "$1"; then grep -m1 '^fuzz: ' "$1" | cut -c1-200
    elif grep -q 'fuzz target exited' "$1"; then
        echo "exited: $(grep -B1 'fuzz target exited' "$1" | head -n 1)"
    else echo "exit status $2"
    fi
}

for bin in "$BUILD"/fuzz/fuzz_*; do
    [ -x "$bin" ] || continue
    case $bin in *.[od]) continue ;; esac
    name=${bin##*/fuzz_}
    work="$BUILD/fuzz/smoke/$name"
    rm -rf "$work"
    mkdir -p "$work/corpus" "$work/failed"
    bad=0
    echo "== fuzz $name"
    for f in "$HERE/corpus/$name"/*; do
        [ -f "$f" ] || continue
        log="$work/run.log"
        timeout 120 "$bin" $OPTS "$f" > "$log" 2>&1
        rc=$?
        if [ $rc -eq 0 ]; then
            cp "$f" "$work/corpus/"
        else
            echo "  FAIL ${f##*/}: $(why "$log" $rc)"
            cp "$f" "$work/failed/"
            cp "$log" "$work/failed/${f##*/}.log"
            bad=$((bad + 1))
        fi
    done
    log="$work/mutate.log"
    timeout $((SECONDS_ + 120)) "$bin" $OPTS -seed=$SEED -max_total_time="$SECONDS_" \
        -print_final_stats=1 -artifact_prefix="$work/failed/" "$work/corpus" > "$log" 2>&1
    rc=$?
    runs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log")
    if [ $rc -ne 0 ]; then
        echo "  FAIL mutation (seed $SEED, ${SECONDS_} s): $(why "$log" $rc); input in $work/failed/"
        bad=$((bad + 1))
    fi
    if [ $bad -eq 0 ]; then
        echo "PASS fuzz $name: $(ls "$HERE/corpus/$name" | wc -l) corpus files, ${runs:-?} runs of mutation"
        passed=$((passed + 1))
    else
        echo "FAIL fuzz $name: $bad failures (inputs and logs in $work/failed/)"
        failed=$((failed + 1))
    fi
done
[ $((passed + failed)) -gt 0 ] || { echo "FAIL no fuzz target built"; failed=1; }
echo "fuzz: $passed passed, $failed failed"
[ $failed -eq 0 ]
