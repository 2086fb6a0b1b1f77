#!/bin/sh
# run.sh BUILD SECONDS - make fuzz (README): each BUILD/fuzz/fuzz_NAME for
# SECONDS (FUZZ_SECONDS), in libFuzzer's fork mode so that a crash, a
# timeout or a leak is saved and the run goes on.  Starts from the
# committed corpus tests/fuzz/corpus/NAME and the inputs earlier runs
# found (BUILD/fuzz/corpus/NAME, kept); what fails is saved in
# BUILD/fuzz/crashes/NAME/ (crash-*, timeout-*, leak-*, oom-*), and each
# saved input is listed as "known" (a file of the committed corpus: a
# reproducer not fixed yet) or "NEW".  Exits 1 if anything new failed.
set -u
BUILD=${1:-build}
SECONDS_=${2:-60}
HERE=$(cd "$(dirname "$0")" && pwd)
OPTS="-timeout=10 -rss_limit_mb=2048 -malloc_limit_mb=1024 -max_len=4096"
export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
new=0

for bin in "$BUILD"/fuzz/fuzz_*; do
    [ -x "$bin" ] || continue
    case $bin in *.[od]) continue ;; esac
    name=${bin##*/fuzz_}
    corpus="$BUILD/fuzz/corpus/$name"
    crashes="$BUILD/fuzz/crashes/$name"
    log="$BUILD/fuzz/$name.log"
    mkdir -p "$corpus" "$crashes"
    echo "== fuzz $name: $SECONDS_ s (log $log)"
    "$bin" $OPTS -fork=1 -ignore_crashes=1 -ignore_timeouts=1 -ignore_ooms=1 \
        -max_total_time="$SECONDS_" -artifact_prefix="$crashes/" \
        "$corpus" "$HERE/corpus/$name" > "$log" 2>&1
    sed -n 's/.*#\([0-9]*\): cov: \([0-9]*\) ft: \([0-9]*\) corp: \([0-9]*\).*/  \1 runs, coverage \2, features \3, corpus \4/p' \
        "$log" | tail -n 1
    known=$(cd "$HERE/corpus/$name" && sha1sum -- * 2>/dev/null | cut -d' ' -f1)
    for f in "$crashes"/*; do
        [ -f "$f" ] || continue
        sum=$(sha1sum "$f" | cut -d' ' -f1)
        if echo "$known" | grep -qx "$sum"; then
            echo "  known $f"
        else
            echo "  NEW   $f"
            new=$((new + 1))
        fi
    done
done
echo "fuzz: $new new failing inputs"
[ $new -eq 0 ]
