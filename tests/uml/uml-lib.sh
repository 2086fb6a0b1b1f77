# uml-lib.sh: booting Debian's user-mode Linux (UML) on the host's root file
# system for a test harness.  Sourced (bash) by tests/vcan/vcan-run and
# tests/systemd/systemd-run; see tests/vcan/README and tests/systemd/README.
#
# The harness defines before calling these:
#   say MSG...        print "PROG: MSG" on stderr
#   need_pkgs MSG...  say what is missing and what to install, exit 2
# and these globals (the lib sets child and tails, and cleans nothing up:
# the harness's EXIT trap kills $child and $tails and removes $run):
#   run         the run folder (mktemp -d under /tmp), seen by UML at the
#               same path through hostfs
#   timeout_s   seconds before UML is killed
#   mem         UML memory (mem=)
#   verbose     1: timings on stderr
#   t0          $EPOCHREALTIME at the start
#
# Files of the run folder that the init inside UML writes and uml_finish
# reads: out, err (the command's streams, followed live), status (its exit
# status, written last), t_cmd, t_done (when it started and ended),
# setup-error (what went wrong in the init), console (UML's console),
# uml.log (linux.uml's own output).

# uml_find OVERRIDE: the UML kernel binary, $uml: OVERRIDE if not empty,
# else linux.uml on PATH (whether it exists is the caller's check).
uml_find() {
    uml=${1:-$(command -v linux.uml 2>/dev/null || echo /usr/bin/linux.uml)}
}

# uml_version: the version of $uml and its module folder (uml_ver,
# uml_moddir); need_pkgs if it does not tell.
uml_version() {
    uml_ver=$("$uml" --version 2>/dev/null | head -n 1)
    [[ $uml_ver =~ ^[0-9][0-9A-Za-z.+~_-]*$ ]] || need_pkgs "cannot tell the version of $uml"
    uml_moddir=/usr/lib/uml/modules/$uml_ver
}

# LD_PRELOAD shim for linux.uml: UML 6.1 passes a fixed 832-byte buffer to
# PTRACE_{GET,SET}REGSET(NT_X86_XSTATE); hosts with a larger XSAVE area
# (AVX-512, PKRU, AMX) refuse the SET with EFAULT and every UML process dies
# ("ptrace set fp regs failed, errno = 14"). The shim keeps a full-size
# shadow per UML register buffer (one per UML task) and overlays UML's part.
uml_write_shim() {
    cat >"$1" <<'EOF'
#define _GNU_SOURCE
#include <dlfcn.h>
#include <elf.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ptrace.h>
#include <sys/types.h>
#include <sys/uio.h>

typedef long (*ptrace_fn)(int, pid_t, void *, void *);
static ptrace_fn real;
static size_t host_size;
#define SLOTS 4096
static struct { void *key; unsigned char *buf; } shadow[SLOTS];

static unsigned char *slot(void *key)
{
	size_t h = (((uintptr_t)key >> 4) * 0x9E3779B97F4A7C15ull) >> 52, i;

	for (i = 0; i < SLOTS; i++) {
		size_t j = (h + i) % SLOTS;
		if (shadow[j].key == key)
			return shadow[j].buf;
		if (!shadow[j].key) {
			shadow[j].buf = calloc(1, host_size);
			if (!shadow[j].buf)
				return NULL;
			shadow[j].key = key;
			return shadow[j].buf;
		}
	}
	shadow[h].key = key;	/* table full: reuse a slot */
	return shadow[h].buf;
}

long ptrace(enum __ptrace_request req, ...)
{
	va_list ap;
	pid_t pid;
	void *addr, *data;
	struct iovec *iov, full;
	unsigned char *sh;

	va_start(ap, req);
	pid = va_arg(ap, pid_t);
	addr = va_arg(ap, void *);
	data = va_arg(ap, void *);
	va_end(ap);
	if (!real)
		real = (ptrace_fn)dlsym(RTLD_NEXT, "ptrace");
	if ((req != PTRACE_GETREGSET && req != PTRACE_SETREGSET) ||
	    (uintptr_t)addr != NT_X86_XSTATE || !data)
		return real(req, pid, addr, data);
	iov = data;
	if (!host_size) {
		full.iov_len = 1 << 20;
		full.iov_base = malloc(full.iov_len);
		if (!full.iov_base || real(PTRACE_GETREGSET, pid, addr, &full) < 0) {
			free(full.iov_base);
			return real(req, pid, addr, data);
		}
		host_size = full.iov_len;
		free(full.iov_base);
	}
	if (host_size <= iov->iov_len || !(sh = slot(iov->iov_base)))
		return real(req, pid, addr, data);
	full.iov_base = sh;
	full.iov_len = host_size;
	if (req == PTRACE_GETREGSET) {
		long r = real(req, pid, addr, &full);
		if (r >= 0) {
			size_t n = full.iov_len < iov->iov_len ? full.iov_len : iov->iov_len;
			memcpy(iov->iov_base, sh, n);
			iov->iov_len = n;
		}
		return r;
	}
	memcpy(sh, iov->iov_base, iov->iov_len);
	return real(req, pid, addr, &full);
}
EOF
}

# uml_build_shim: build the shim in $run (with cc or gcc) and set
# uml_preload to the command prefix that loads it (empty without a
# compiler, or if it does not build: a warning then, and uml_finish names
# the missing compiler if UML's processes die of it).
uml_build_shim() {
    uml_preload=()
    if command -v cc >/dev/null 2>&1 || command -v gcc >/dev/null 2>&1; then
        local cc; cc=$(command -v cc || command -v gcc)
        uml_write_shim "$run/xstate.c"
        if "$cc" -O2 -shared -fPIC -o "$run/xstate.so" "$run/xstate.c" >"$run/cc.log" 2>&1; then
            uml_preload=(env "LD_PRELOAD=$run/xstate.so")
        else
            say "warning: could not build the xstate shim:"; cat "$run/cc.log" >&2
        fi
    fi
}

# uml_prepare INIT: the common contents of the run folder: the init (a
# copy of INIT, $run/init), the UML module folder as
# $run/modroot/lib/modules/<ver> (for modprobe -d; the host's /lib/modules
# is not touched), the caller's command (cmd, NUL-separated), environment
# (env, env -0) and working directory (cwd), and empty out, err, console.
# The command is "$@" after INIT.
uml_prepare() {
    local init=$1; shift
    [ -r "$init" ] || { say "missing $init"; exit 2; }
    mkdir -p "$run/modroot/lib/modules" "$run/uml" || exit 2
    ln -s "$uml_moddir" "$run/modroot/lib/modules/$uml_ver" || exit 2
    cp "$init" "$run/init" && chmod 755 "$run/init" || exit 2
    printf '%s\0' "$@" >"$run/cmd"
    env -0 >"$run/env"
    pwd -P >"$run/cwd" || exit 2
    : >"$run/out"; : >"$run/err"; : >"$run/console"
}

# uml_boot UMID ROOTMODE ARGS...: boot $uml with $run/init as init on the
# host's root (ROOTMODE rw or ro), the extra kernel arguments ARGS (the
# run folder's name=value for the init among them), following $run/out
# and $run/err on our stdout and stderr until UML has gone; bounded by
# $timeout_s.  Sets uml_rc (timeout(1)'s status: 124 or 137 when it
# killed UML) and uml_t_end.
uml_boot() {
    local umid=$1 rootmode=$2; shift 2
    # timeout(1) puts itself and UML (with UML's helper processes) in a
    # process group of their own and kills that group on expiry.
    timeout -k 3 "$timeout_s" "${uml_preload[@]}" "$uml" \
        "mem=$mem" root=/dev/root rootfstype=hostfs rootflags=/ "$rootmode" \
        "init=$run/init" "umid=$umid" "uml_dir=$run/uml" \
        con0=fd:3,fd:4 con=null ssl=null "$@" \
        3</dev/null 4>"$run/console" </dev/null >"$run/uml.log" 2>&1 &
    child=$!
    # The command's stdout/stderr are files on the host (hostfs writes go
    # straight through): follow them live; each tail ends by itself after
    # UML has gone and it has read its file to the end.
    tail -q -c +1 -f --pid="$child" -s 0.1 "$run/out" &
    tails=$!
    tail -q -c +1 -f --pid="$child" -s 0.1 "$run/err" >&2 &
    tails="$tails $!"
    wait "$child"
    uml_rc=$?
    child=""
    uml_t_end=$EPOCHREALTIME
    # shellcheck disable=SC2086
    wait $tails 2>/dev/null
    tails=""
}

# uml_finish WHAT: exit with the command's status if the init wrote one;
# else 124 (timed out), 125 (UML ended after the command had started), or
# need_pkgs (2: UML never reached the command; WHAT says what it did not
# reach, e.g. "the command").
uml_finish() {
    local what=$1
    if [ -s "$run/status" ]; then
        local status; status=$(cat "$run/status")
        if [ "$verbose" = 1 ]; then
            local tb tc
            tb=$(cat "$run/t_cmd" 2>/dev/null)
            tc=$(cat "$run/t_done" 2>/dev/null)
            say "$(awk -v a="$t0" -v b="${tb:-0}" -v c="${tc:-0}" -v d="$uml_t_end" \
                'BEGIN { printf "boot to command %.2f s, command %.2f s, total %.2f s", b-a, c-b, d-a }')"
        fi
        [[ $status =~ ^[0-9]+$ ]] || { say "bad status '$status'"; exit 125; }
        exit "$status"
    fi
    if [ "$uml_rc" = 124 ] || [ "$uml_rc" = 137 ]; then
        say "timed out after ${timeout_s} s; user-mode Linux killed"
        [ -e "$run/t_cmd" ] || uml_diagnose
        exit 124
    fi
    uml_diagnose
    if [ -e "$run/t_cmd" ]; then
        say "user-mode Linux ended (status $uml_rc) before $what finished"
        exit 125
    fi
    if grep -q 'ptrace set fp regs failed' "$run/console" 2>/dev/null; then
        need_pkgs "user-mode Linux cannot run processes on this CPU without the xstate shim: install a C compiler (gcc)"
    fi
    need_pkgs "user-mode Linux did not reach $what (status $uml_rc)"
}

uml_diagnose() {
    if [ -s "$run/setup-error" ]; then
        say "setup inside user-mode Linux failed:"; sed 's/^/  /' "$run/setup-error" >&2
    fi
    say "last console lines:"
    grep -v '^[[:space:]]*$' "$run/console" | tail -n "${uml_console_lines:-15}" | sed 's/^/  | /' >&2
    if [ -s "$run/uml.log" ]; then
        tail -n 5 "$run/uml.log" | sed 's/^/  uml: /' >&2
    fi
}
