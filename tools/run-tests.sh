#!/bin/sh
# run-tests.sh BUILD - every test: the C unit tests (plain and under
# ASan+UBSan), the fuzz targets' smoke (tests/fuzz, one test per
# target), cppcheck (one test), pytest, then pytest's daemon-level integration
# tests again against the ASan+UBSan fkfd, and the Modbus server's
# against the ThreadSanitizer harness.  Ends with one line, "N passed,
# N failed", and a non-zero status if anything failed or no test ran.
set -u
BUILD=${1:-build}
RESULTS="$BUILD/test-results"
rm -rf "$RESULTS"
mkdir -p "$RESULTS"
passed=0
failed=0

count() { # count FILE: add the "N passed, N failed" line of FILE
    line=$(grep -E '[0-9]+ passed, [0-9]+ failed' "$1" | tail -n 1)
    p=$(echo "$line" | sed -E 's/^(.*[^0-9])?([0-9]+) passed.*/\2/')  # all its digits
    f=$(echo "$line" | sed -E 's/.* ([0-9]+) failed.*/\1/')
    passed=$((passed + ${p:-0}))
    failed=$((failed + ${f:-0}))
}

export ASAN_OPTIONS=detect_leaks=1:abort_on_error=1
export UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
for flavour in plain san; do
    for t in $(find "$BUILD/$flavour/tests/unit" -type f -name 'test_*' ! -name '*.[od]' 2>/dev/null | sort); do
        [ -x "$t" ] || continue
        name="$flavour/$(basename "$t")"
        echo "== unit $name"
        log="$RESULTS/$(echo "$name" | tr / _).log"
        "$t" > "$log" 2>&1
        rc=$?
        cat "$log"
        if grep -qE '[0-9]+ passed, [0-9]+ failed' "$log"; then
            count "$log"
            # a crash after the summary line still counts as a failure
            [ $rc -eq 0 ] || { grep -q ' 0 failed' "$log" && failed=$((failed + 1)); }
        else
            echo "FAIL $name: exited $rc before its summary"
            failed=$((failed + 1))
        fi
    done
done

# the fuzz targets: each over its committed corpus, then a short seeded
# mutation (tests/fuzz/README); one result per target
echo "== fuzz"
log="$RESULTS/fuzz.log"
tests/fuzz/smoke.sh "$BUILD" > "$log" 2>&1
rc=$?
cat "$log"
if grep -qE '[0-9]+ passed, [0-9]+ failed' "$log"; then
    count "$log"
else
    echo "FAIL fuzz: exited $rc before its summary"
    failed=$((failed + 1))
fi

# cppcheck on the C sources: one test (the Makefile's cppcheck target
# says which checks and why)
echo "== cppcheck"
if make --no-print-directory -s BUILD="$BUILD" cppcheck > "$RESULTS/cppcheck.log" 2>&1; then
    passed=$((passed + 1))
else
    cat "$RESULTS/cppcheck.log"
    echo "FAIL cppcheck"
    failed=$((failed + 1))
fi

pytest_run() { # pytest_run NAME [ARGS...]: pytest, its junit counts added
    name=$1
    shift
    "$BUILD/venv/bin/python" -m pytest -q -p no:cacheprovider -c tests/pytest.ini --rootdir=. \
        --junitxml="$RESULTS/$name.xml" "$@" 2>&1
    rc=$?
    pp=0 pf=0 ps=0
    if [ -f "$RESULTS/$name.xml" ]; then
        eval "$("$BUILD/venv/bin/python" - "$RESULTS/$name.xml" <<'PY'
import sys, xml.etree.ElementTree as ET
root = ET.parse(sys.argv[1]).getroot()
suites = [root] if root.tag == "testsuite" else list(root)
t = sum(int(s.get("tests", 0)) for s in suites)
bad = sum(int(s.get("failures", 0)) + int(s.get("errors", 0)) for s in suites)
skip = sum(int(s.get("skipped", 0)) for s in suites)
print(f"pp={t - bad - skip} pf={bad} ps={skip}")
PY
)"
        passed=$((passed + pp))
        failed=$((failed + pf))
        # a skipped test hides a missing dependency: it counts as a failure
        failed=$((failed + ps))
        [ "$ps" -eq 0 ] || echo "FAIL $name: $ps tests skipped; nothing may be skipped"
    fi
    if [ $rc -ne 0 ] && [ $((pf + ps)) -eq 0 ]; then
        echo "FAIL $name exited $rc"
        failed=$((failed + 1))
    fi
}

echo "== pytest"
pytest_run pytest

# The same daemon-level tests against build/san/fkfd and the san harness
# (tests/integration/conftest.py fails a test on any sanitizer report or
# abort, also at teardown).  Not the tests whose cost is boots and builds
# (user-mode Linux: test_can, test_systemd, test_vcan_harness; the package:
# test_package), nor test_tsan (a ThreadSanitizer run already), nor
# test_make_install_into_destdir (it installs the plain fkfd).  The crash
# loop takes 20 of its rounds here: the san run is for memory errors on
# its paths (restore, a truncated or a corrupt file), which those cover.
echo "== pytest, ASan+UBSan fkfd"
I=tests/integration
FKFD_FLAVOUR=san FKFD_CRASH_ROUNDS=20 pytest_run pytest-san \
    $I/test_daemon.py $I/test_mbserver.py $I/test_persist.py $I/test_status.py \
    $I/test_service.py $I/test_lcm.py \
    --deselect $I/test_service.py::test_make_install_into_destdir

# The server harness under ThreadSanitizer: its thread serving while the
# main thread publishes (test_tsan.py has the daemon's threads).
echo "== pytest, ThreadSanitizer harness"
FKFD_FLAVOUR=tsan pytest_run pytest-tsan $I/test_mbserver.py

# where the user-mode Linux tests ran (test_systemd.py writes it)
[ -f "$RESULTS/where.log" ] && sort -u "$RESULTS/where.log"
[ $passed -gt 0 ] || { echo "FAIL no test ran"; failed=$((failed + 1)); }

echo "$passed passed, $failed failed"
[ $failed -eq 0 ]
