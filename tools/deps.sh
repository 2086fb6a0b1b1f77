#!/bin/sh
# deps.sh [--deb] BUILD - install what the build and the tests need on
# Debian 12.  Idempotent: installs only what is missing.  As root it runs
# apt-get; as another user it prints the apt-get line to run and stops.
# Then it builds the pinned Python test environment under BUILD/venv.
# --deb (make deb): the packages only, no Python environment.
set -eu
DEB=no
if [ "${1:-}" = --deb ]; then
    DEB=yes
    shift
fi
BUILD=${1:-build}
HERE=$(cd "$(dirname "$0")" && pwd)

# Debian packages, one purpose each:
#   build-essential pkg-config  compilers, make, pkg-config
#   libeigen3-dev               the core's linear algebra
#   python3 python3-venv        the pinned test environment
#   libmodbus-dev libconfig-dev libsystemd-dev   the daemon's libraries
#   socat                       pty pairs for Modbus RTU tests and the demo
#   gnuplot-nox                 the demo's plot
#   liblcm-dev                  the LCM C library fkfd publishes with
#   libglib2.0-dev              lcm.pc requires glib-2.0: pkg-config lcm fails without it
#   liblcm-bin liblcm-java      lcm-gen, lcm-logger; lcm.jar for lcm-spy
#   default-jdk-headless        javac, jar, java: the types jar, lcm-spy
#   libjchart2d-java            lcm-spy's charts (jchart2d.jar)
#   xvfb xauth                  headless lcm-spy in the tests (xvfb-run)
#   iproute2                    ip: the tests' private network namespace
#   user-mode-linux kmod can-utils   vcan inside user-mode Linux (tests/vcan),
#                               candump/cansend as CAN peers
#   systemd                     systemd-analyze verify for the unit file
#   groff-base man-db           the man pages rendered and checked (man -l)
#   cppcheck                    static analysis of the C sources (make cppcheck)
#   clang libclang-rt-14-dev    the fuzz targets (tests/fuzz): clang, libFuzzer
#                               and clang's sanitizers (a recommends only)
PACKAGES="build-essential pkg-config libeigen3-dev python3 python3-venv
          libmodbus-dev libconfig-dev libsystemd-dev socat gnuplot-nox
          liblcm-dev libglib2.0-dev
          liblcm-bin liblcm-java default-jdk-headless libjchart2d-java
          xvfb xauth iproute2 user-mode-linux kmod can-utils systemd
          groff-base man-db cppcheck clang libclang-rt-14-dev"
# For make deb only: Debian's own packaging tools.  make check builds the
# package too (tests/integration/test_package.py), so they are installed
# whenever this runs; drop this line and that test to keep them off.
#   debhelper dpkg-dev          dpkg-buildpackage, dh and its helpers
#   lintian                     the package checker make deb runs
DEB_PACKAGES="debhelper dpkg-dev lintian"
PACKAGES="$PACKAGES $DEB_PACKAGES"

missing=""
for p in $PACKAGES; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" ||
        missing="$missing $p"
done
if [ -n "$missing" ]; then
    if [ "$(id -u)" -ne 0 ]; then
        echo "deps: missing Debian packages. Run as root:" >&2
        echo "  apt-get update && apt-get install -y$missing" >&2
        exit 1
    fi
    echo "deps: installing$missing"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq --no-install-recommends $missing
fi

[ "$DEB" = no ] || exit 0

# Pinned Python test environment (numpy references, pytest), rebuilt when
# the requirements change.  The stamp is written last: an interrupted
# build is redone on the next run.
REQ="$HERE/requirements.txt"
PY=/usr/bin/python3
stamp="$(sha256sum < "$REQ" | cut -d' ' -f1) $PY"
if [ "$(cat "$BUILD/venv/.stamp" 2>/dev/null)" != "$stamp" ]; then
    echo "deps: building the Python test environment in $BUILD/venv"
    mkdir -p "$BUILD"
    "$PY" -m venv --clear "$BUILD/venv"
    "$BUILD/venv/bin/python" -m pip install -q --disable-pip-version-check -r "$REQ"
    echo "$stamp" > "$BUILD/venv/.stamp"
fi
