# fkfd - the one build.  GNU make, no autotools.
#
#   make            build everything (build/)
#   make demo       simulated plant + fkfd: calibrations found, a plot
#   make deps       install what the build and tests need (Debian 12, root)
#   make check      deps, build, every test (also under ASan+UBSan)
#   make fuzz       each libFuzzer target for FUZZ_SECONDS (60), failures kept
#                   in build/fuzz/crashes/ (tests/fuzz/README)
#   make bench      core and daemon benchmarks, targets marked -> build/bench/
#                   (BENCH_ARGS=--quick: a smoke run of seconds)
#   make spy        lcm-spy with fkfd's types (SPY_ARGS=--lcm-url=...)
#   make install    fkfd, the template configuration, the systemd units, man
#                   pages, LCM types (PREFIX, DESTDIR; make uninstall)
#   make deb        the Debian package, built by debhelper in build/deb
#   make clean

BUILD    ?= build
CC       ?= cc
CXX      ?= c++
PYTHON   ?= python3
PKGS     := eigen3
DAEMON_PKGS := libmodbus libconfig libsystemd

# LCM message types: C generated from lcm/fkf.lcm by lcm-gen at build time
# into $(BUILD)/gen/lcm (never committed).  lcm-gen -c names its files
# PACKAGE_TYPE.c/.h: one per struct of lcm/fkf.lcm.
LCM_TYPES   := fkf_estimate_t fkf_health_t fkf_samples_t
LCM_GEN_DIR := $(BUILD)/gen/lcm
LCM_GEN     := $(LCM_TYPES:%=$(LCM_GEN_DIR)/%.c) $(LCM_TYPES:%=$(LCM_GEN_DIR)/%.h)
# Not silenced like DAEMON_PKGS: lcm.pc requires glib-2.0.pc (libglib2.0-dev),
# and without it pkg-config's own message says what is missing.
LCM_CFLAGS   = $(shell pkg-config --cflags lcm)
LCM_LIBS     = $(shell pkg-config --libs lcm)

# Eigen's level-3 kernels (GEMM, TRSM, LLT) take their cache-blocking buffers
# with alloca up to this size, with malloc above it.  4 MiB keeps fkf_step
# free of heap allocation up to about m = 1000 calibration parameters while
# staying well inside an 8 MiB thread stack (README, "Memory").
EIGEN_DEFS := -DEIGEN_STACK_ALLOCATION_LIMIT=4194304 -DEIGEN_MPL2_ONLY

WARN     := -Wall -Wextra -Werror
CFLAGS   ?= -O2 -g
CXXFLAGS ?= -O2 -g

# The layers (README, "Layout").  Each folder is compiled with its own
# and the lower layers' include paths only, so that a backward include
# (an engine file including a driver's header, an output including
# drivers/) does not compile:
#     base, core  <-  engine  <-  drivers  <-  outputs  <-  app
# Outputs never see drivers/: bus counters reach them as engine/stats.h.
# Each library's flags go to the layer that uses it: libconfig to the
# engine's parser, libmodbus to the drivers (and the plant simulator).
pkg_cflags = $(shell pkg-config --cflags $1 2>/dev/null)
INC_base    := -Isrc/base
INC_core    := -Icore/include
INC_engine  := -Isrc/engine $(INC_base) $(INC_core) $(call pkg_cflags,libconfig)
INC_drivers := -Idrivers $(INC_engine) $(call pkg_cflags,libmodbus)
INC_outputs := -Isrc/outputs $(INC_engine) -I$(LCM_GEN_DIR) $(LCM_CFLAGS)
INC_app     := -Isrc/app $(INC_outputs) -Idrivers $(call pkg_cflags,libsystemd)
INC_tools   := -Itools $(INC_app) $(call pkg_cflags,libmodbus)
INC_support := -Itests/unit/support
# the include path of the folder a source file is in
inc_of = $(strip \
    $(if $(filter src/base/%,$1),$(INC_base),\
    $(if $(filter core/% tests/ref/% bench/% tests/unit/core/%,$1),$(INC_core) $(INC_support),\
    $(if $(filter src/engine/%,$1),$(INC_engine),\
    $(if $(filter drivers/%,$1),$(INC_drivers),\
    $(if $(filter src/outputs/%,$1),$(INC_outputs),\
    $(if $(filter tests/unit/base/%,$1),$(INC_base) $(INC_support),\
    $(if $(filter tests/unit/engine/%,$1),$(INC_engine) $(INC_support),\
    $(if $(filter tests/unit/drivers/%,$1),$(INC_drivers) $(INC_support),\
    $(if $(filter tests/unit/outputs/%,$1),$(INC_outputs) $(INC_support),\
    $(if $(filter tools/%,$1),$(INC_tools),\
    $(INC_app) $(INC_support))))))))))))

ALL_CFLAGS   = -std=c11 -D_GNU_SOURCE $(WARN) $(CPPFLAGS) $(CFLAGS)
ALL_CXXFLAGS = -std=c++17 $(WARN) $(CPPFLAGS) $(CXXFLAGS) $(INC_core) $(EIGEN_DEFS) \
               $(shell pkg-config --cflags $(PKGS) 2>/dev/null)
LDLIBS   = -lstdc++ -lm
DAEMON_LIBS = $(shell pkg-config --libs $(DAEMON_PKGS) 2>/dev/null) $(LCM_LIBS) -lpthread

SAN_FLAGS := -fsanitize=address,undefined -fno-omit-frame-pointer \
             -fno-sanitize-recover=all

# every C file below a folder
csrc = $(shell find $1 -name '*.c' 2>/dev/null | sort)
CORE_SRC := $(wildcard core/*.cpp)
# the daemon's objects, in a library that the unit tests link as well
FKFD_SRC := $(filter-out src/app/main.c,$(call csrc,src drivers))
# A tool is one file, tools/NAME.c, or a folder of several, tools/NAME/
# with its main() in main.c; either becomes $(BUILD)/plain/tools/NAME.
TOOL_SRC := $(wildcard tools/*.c)
TOOL_DIRS := $(patsubst %/main.c,%,$(wildcard tools/*/main.c))
UNIT_SRC := $(shell find tests/unit -name 'test_*.c' -o -name 'test_*.cpp' | sort)
UNIT_SUP := $(call csrc,tests/unit/support)
REF_SRC  := $(wildcard tests/ref/*.c)
BENCH_SRC:= $(wildcard bench/*.cpp)

# Two flavours of every object: plain and sanitized.
define flavour
$(1)_CORE_OBJ := $$(CORE_SRC:%.cpp=$(BUILD)/$(1)/%.o)
$(1)_FKFD_OBJ := $$(FKFD_SRC:%.c=$(BUILD)/$(1)/%.o)
$(1)_SUP_OBJ  := $$(UNIT_SUP:%.c=$(BUILD)/$(1)/%.o)
$(1)_LCM_OBJ  := $$(LCM_TYPES:%=$(BUILD)/$(1)/gen/lcm/%.o)
$(1)_UNIT_BIN := $$(basename $$(patsubst %,$(BUILD)/$(1)/%,$$(filter-out $(3),$$(UNIT_SRC))))

$(1)_CORE_LIB ?= $$($(1)_CORE_OBJ)
$(BUILD)/$(1)/libfkfcore.a: $$($(1)_CORE_LIB)
	@mkdir -p $$(@D)
	@rm -f $$@
	$$(AR) rcs $$@ $$(filter %.o,$$^)

$(BUILD)/$(1)/libfkfd.a: $$($(1)_FKFD_OBJ) $$($(1)_LCM_OBJ)
	@mkdir -p $$(@D)
	@rm -f $$@
	$$(AR) rcs $$@ $$^

$(BUILD)/$(1)/fkfd: $(BUILD)/$(1)/src/app/main.o $(BUILD)/$(1)/libfkfd.a $(BUILD)/$(1)/libfkfcore.a
	$$(CXX) $(2) $$(LDFLAGS) -o $$@ $$^ $$(DAEMON_LIBS) $$(LDLIBS)

$(BUILD)/$(1)/tools/%: $(BUILD)/$(1)/tools/%.o $(BUILD)/$(1)/libfkfd.a $(BUILD)/$(1)/libfkfcore.a
	$$(CXX) $(2) $$(LDFLAGS) -o $$@ $$^ $$(DAEMON_LIBS) $$(LDLIBS)

$(BUILD)/$(1)/%.o: %.cpp
	@mkdir -p $$(@D)
	$$(CXX) $$(ALL_CXXFLAGS) $(2) -MMD -MP -c -o $$@ $$<

# Order-only: any C file may include a generated header, and on a fresh
# build there is no .d file yet to say which.
$(BUILD)/$(1)/%.o: %.c | $(LCM_GEN)
	@mkdir -p $$(@D)
	$$(CC) $$(ALL_CFLAGS) $$(call inc_of,$$<) $(2) -MMD -MP -c -o $$@ $$<

$(BUILD)/$(1)/gen/lcm/%.o: $(LCM_GEN_DIR)/%.c
	@mkdir -p $$(@D)
	$$(CC) $$(ALL_CFLAGS) $$(LCM_CFLAGS) -I$(LCM_GEN_DIR) $(2) -MMD -MP -c -o $$@ $$<

$(BUILD)/$(1)/tests/unit/%: $(BUILD)/$(1)/tests/unit/%.o $$($(1)_SUP_OBJ) $(BUILD)/$(1)/libfkfd.a $(BUILD)/$(1)/libfkfcore.a
	$$(CXX) $(2) $$(LDFLAGS) -o $$@ $$^ $$(DAEMON_LIBS) $$(LDLIBS)

$(BUILD)/$(1)/tests/ref/%: $(BUILD)/$(1)/tests/ref/%.o $(BUILD)/$(1)/libfkfcore.a
	$$(CXX) $(2) $$(LDFLAGS) -o $$@ $$^ $$(LDLIBS)

$(BUILD)/$(1)/tests/harness/%: $(BUILD)/$(1)/tests/harness/%.o $(BUILD)/$(1)/libfkfd.a $(BUILD)/$(1)/libfkfcore.a
	$$(CXX) $(2) $$(LDFLAGS) -o $$@ $$^ $$(DAEMON_LIBS) $$(LDLIBS)
endef

# ---- instruction-set variants of the core (README, "The estimator core") --
# The plain flavour's core is built three times: baseline (any x86-64),
# -march=x86-64-v3 (AVX2, FMA) and -march=x86-64-v4 (AVX-512).  Each set
# of objects is linked into one object (tools/isa-variant.sh) whose only
# global symbols are its C API renamed fkf_V_* (every Eigen and std
# template instance made local, so that no AVX-512 copy of an inline
# function can be picked by the linker for the baseline code), and
# core/dispatch/fkf_dispatch.cpp defines the C API, calling the variant
# chosen at the first call from the CPU's features (FKF_ISA overrides).
# The other flavours (san, tsan, fuzz) build the baseline core only.
# ISA_VARIANTS= (empty) builds the baseline core alone, without dispatch.
ISA_VARIANTS ?= v3 v4
ISA_MARCH_v3 := -march=x86-64-v3
# gcc 12 takes the self-initialisation in its own _mm256_undefined_pd
# (avxintrin.h), inlined into the core by Eigen's AVX-512 kernels, for a
# use of an uninitialised value (GCC bug 105593, fixed in gcc 13), so
# both uninitialised-value warnings are off for v4 only (the same
# sources are checked for them in the baseline build).
ISA_MARCH_v4 := -march=x86-64-v4 -Wno-uninitialized -Wno-maybe-uninitialized
ISA_DIR      := $(BUILD)/plain/isa
# Eigen 3.4's AVX kernels do not compile warning-free (an unused variable
# in PacketMath.h): its folder as a system one (which an -I of the same
# folder yields to), so that -Werror stays on for the core's own code.
ISA_EIGEN     = $(patsubst -I%,-isystem %,$(shell pkg-config --cflags $(PKGS) 2>/dev/null))
define isa_variant
$(ISA_DIR)/$(1)/%.o: %.cpp
	@mkdir -p $$(@D)
	$$(CXX) $$(ALL_CXXFLAGS) $$(ISA_EIGEN) $(ISA_MARCH_$(1)) -MMD -MP -c -o $$@ $$<
endef
$(foreach v,$(ISA_VARIANTS),$(eval $(call isa_variant,$(v))))
isa_objs = $(if $(filter base,$1),$(CORE_SRC:%.cpp=$(BUILD)/plain/%.o),$(CORE_SRC:%.cpp=$(ISA_DIR)/$1/%.o))
define isa_link
$(ISA_DIR)/core-$(1).o: $(call isa_objs,$(1)) tools/isa-variant.sh
	@mkdir -p $$(@D)
	tools/isa-variant.sh $(1) $$@ $(call isa_objs,$(1))
endef
$(foreach v,base $(ISA_VARIANTS),$(eval $(call isa_link,$(v))))
# Which variants the plain core holds, in a file rewritten only when
# ISA_VARIANTS changes: the archive and the dispatch depend on it, so that
# `make ISA_VARIANTS=...` rebuilds them instead of linking a stale mix.
ISA_STAMP := $(ISA_DIR)/variants
$(shell mkdir -p $(ISA_DIR) && [ -f $(ISA_STAMP) ] && \
    [ "$$(cat $(ISA_STAMP))" = "$(strip $(ISA_VARIANTS))" ] || \
    echo "$(strip $(ISA_VARIANTS))" > $(ISA_STAMP))
$(BUILD)/plain/libfkfcore.a $(BUILD)/plain/core/dispatch/fkf_dispatch.o: $(ISA_STAMP)
ifneq ($(strip $(ISA_VARIANTS)),)
$(BUILD)/plain/core/dispatch/fkf_dispatch.o: CPPFLAGS += $(ISA_VARIANTS:%=-DFKF_ISA_HAVE_%)
plain_CORE_LIB := $(BUILD)/plain/core/dispatch/fkf_dispatch.o \
                  $(patsubst %,$(ISA_DIR)/core-%.o,base $(ISA_VARIANTS))
endif
.SECONDARY: $(foreach v,$(ISA_VARIANTS),$(CORE_SRC:%.cpp=$(ISA_DIR)/$(v)/%.o))

$(eval $(call flavour,plain,))
# The allocation-counting test interposes malloc, as the sanitizers do.
# test_can_poll runs inside user-mode Linux (no SocketCAN on the host),
# whose smaller address space leaves no room for ASan's shadow memory.
$(eval $(call flavour,san,$(SAN_FLAGS) -DEIGEN_RUNTIME_NO_MALLOC,tests/unit/core/test_alloc_% tests/unit/drivers/test_can_poll.c))

# ---- fuzzing (tests/fuzz/README) -------------------------------------------
# A third flavour, built by clang: libFuzzer needs clang's coverage
# instrumentation in every object it explores.  The objects get
# fuzzer-no-link (coverage, no main); only a target's link adds libFuzzer's
# main.  No unit test is built in this flavour.  make fuzz runs each target
# FUZZ_SECONDS (new crashes: $(BUILD)/fuzz/crashes/NAME/); make check runs
# tests/fuzz/smoke.sh over each committed corpus.
FUZZ_FLAGS := -fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer \
              -fno-sanitize-recover=all
FUZZ_SRC   := $(wildcard tests/fuzz/fuzz_*.c)
FUZZ_BIN   := $(FUZZ_SRC:tests/fuzz/%.c=$(BUILD)/fuzz/%)
FUZZ_SECONDS ?= 60
$(BUILD)/fuzz/%: CC := clang
$(BUILD)/fuzz/%: CXX := clang++
$(eval $(call flavour,fuzz,$(FUZZ_FLAGS),$(UNIT_SRC)))
$(BUILD)/fuzz/fuzz_%: $(BUILD)/fuzz/tests/fuzz/fuzz_%.o $(BUILD)/fuzz/libfkfd.a $(BUILD)/fuzz/libfkfcore.a
	$(CXX) -fsanitize=fuzzer,address,undefined $(LDFLAGS) -o $@ $^ $(DAEMON_LIBS) $(LDLIBS)
.SECONDARY: $(FUZZ_SRC:%.c=$(BUILD)/fuzz/%.o)
.PHONY: fuzz fuzz-build
fuzz-build: $(FUZZ_BIN)
fuzz: deps
	@$(MAKE) --no-print-directory fuzz-build
	@tests/fuzz/run.sh $(BUILD) $(FUZZ_SECONDS)

# A multi-file tool: every C file of its folder, compiled on its own,
# linked with the daemon's library like a one-file tool.  The objects go
# to NAME.objs/, since the program itself takes the folder's name.
define tool_dir
$(BUILD)/$(1)/$(2): $$(patsubst $(2)/%.c,$(BUILD)/$(1)/$(2).objs/%.o,$$(call csrc,$(2))) \
        $(BUILD)/$(1)/libfkfd.a $(BUILD)/$(1)/libfkfcore.a
	$$(CXX) $(3) $$(LDFLAGS) -o $$@ $$^ $$(DAEMON_LIBS) $$(LDLIBS)

$(BUILD)/$(1)/$(2).objs/%.o: $(2)/%.c | $(LCM_GEN)
	@mkdir -p $$(@D)
	$$(CC) $$(ALL_CFLAGS) $$(call inc_of,$$<) $(3) -MMD -MP -c -o $$@ $$<
endef
$(foreach t,$(TOOL_DIRS),$(eval $(call tool_dir,plain,$(t),)))
$(foreach t,$(TOOL_DIRS),$(eval $(call tool_dir,san,$(t),$(SAN_FLAGS))))

# lcm-gen writes into an existing folder only.
$(LCM_GEN) &: lcm/fkf.lcm
	@mkdir -p $(LCM_GEN_DIR)
	lcm-gen -c --c-cpath $(LCM_GEN_DIR) --c-hpath $(LCM_GEN_DIR) lcm/fkf.lcm

REF_BIN   := $(basename $(REF_SRC:%=$(BUILD)/plain/%))
TOOL_BIN  := $(basename $(TOOL_SRC:%=$(BUILD)/plain/%)) $(TOOL_DIRS:%=$(BUILD)/plain/%)
HARNESS_BIN := $(basename $(patsubst %,$(BUILD)/plain/%,$(wildcard tests/harness/*.c)))
DAEMON_BIN := $(BUILD)/plain/fkfd $(BUILD)/san/fkfd
BENCH_BIN := $(basename $(BENCH_SRC:%=$(BUILD)/bench/%))

# ---- sanitizers and static analysis (README, "Tests") ----------------------
# The integration tests run a second time against the ASan+UBSan fkfd
# and mbserver harness (FKFD_FLAVOUR=san, tools/run-tests.sh), and the
# threaded daemon (tests/integration/test_tsan.py) and the server harness
# (test_mbserver.py) once under ThreadSanitizer: a third flavour, those
# two only (no unit tests: the filter drops them all).
SAN_BIN   := $(BUILD)/san/tests/harness/mbserver_harness $(BUILD)/tsan/fkfd \
             $(BUILD)/tsan/tests/harness/mbserver_harness
all: $(SAN_BIN)
$(eval $(call flavour,tsan,-fsanitize=thread -fno-omit-frame-pointer,$(UNIT_SRC)))
# cppcheck on fkfd's C sources (make cppcheck; make check counts it as one
# test).  Checks: warning (likely bugs), style (dead code, redundant
# conditions, precedence), performance, portability; not "information"
# (cppcheck is given no system headers, on purpose: it reads POSIX through
# --library=posix), and not variableScope: declaring at the top of a
# function is this code's (chrony's) style, not a defect.  Every layer's
# include path at once: the layering is the compiler's to enforce (inc_of).
# A cppcheck false positive is silenced inline, with a comment saying why.
CPPCHECK_SRC := src drivers $(TOOL_SRC) $(TOOL_DIRS)
CPPCHECK := cppcheck -q --std=c11 --library=posix -D_GNU_SOURCE \
    --enable=warning,style,performance,portability --suppress=variableScope \
    --error-exitcode=1 --inline-suppr \
    -Isrc/base -Icore/include -Isrc/engine -Idrivers -Isrc/outputs -Isrc/app \
    $(TOOL_DIRS:%=-I%) -I$(LCM_GEN_DIR)
.PHONY: cppcheck
cppcheck: $(LCM_GEN)
	$(CPPCHECK) $(CPPCHECK_SRC)

# The core benchmark is built with the core's own flags (ALL_CXXFLAGS), so
# that its dense references run the same Eigen kernels as the core does.
# make all builds it: make check runs its --quick smoke run
# (tests/integration/test_bench.py).
all: $(BENCH_BIN)
$(BUILD)/bench/bench/%: bench/%.cpp $(BUILD)/plain/libfkfcore.a
	@mkdir -p $(@D)
	$(CXX) $(ALL_CXXFLAGS) $(LDFLAGS) -o $@ $< $(BUILD)/plain/libfkfcore.a $(LDLIBS)

# The same benchmark built per instruction-set level (make bench only):
# its dense references then run that level's Eigen kernels against the
# FKF core of the same level (core_bench.cpp sets FKF_ISA from the level
# it is compiled for; on a CPU without the level it says unsupported).
BENCH_ISA_BIN := $(ISA_VARIANTS:%=$(BUILD)/bench/core_bench_%)
$(BUILD)/bench/core_bench_%: bench/core_bench.cpp $(BUILD)/plain/libfkfcore.a
	@mkdir -p $(@D)
	$(CXX) $(ALL_CXXFLAGS) $(ISA_EIGEN) $(ISA_MARCH_$*) $(LDFLAGS) -o $@ $< \
	    $(BUILD)/plain/libfkfcore.a $(LDLIBS)

# The machine's peak per instruction-set level (bench/peak/gemm.cpp): one
# program per level, each a process of its own (Eigen built for two levels
# in one program would share inline functions across them), with the
# core variants' flags (ISA_MARCH_*, ISA_EIGEN).
PEAK_BIN := $(BUILD)/bench/peak_base $(BUILD)/bench/peak_v3 $(BUILD)/bench/peak_v4
$(BUILD)/bench/peak_%: bench/peak/gemm.cpp
	@mkdir -p $(@D)
	$(CXX) $(ALL_CXXFLAGS) $(ISA_EIGEN) $(ISA_MARCH_$*) \
	    -DPEAK_NAME='"$* $(or $(firstword $(ISA_MARCH_$*)),(default flags))"' \
	    $(LDFLAGS) -o $@ $< $(LDLIBS)

# The daemon benchmark's own Modbus peers (bench/daemon_bench.py): a bare
# libmodbus server loop and a load/latency client, plain C on libmodbus.
BENCH_C_BIN := $(patsubst bench/%.c,$(BUILD)/bench/bench/%,$(wildcard bench/*.c))
$(BUILD)/bench/bench/%: bench/%.c
	@mkdir -p $(@D)
	$(CC) $(ALL_CFLAGS) $(call pkg_cflags,libmodbus) $(LDFLAGS) -o $@ $< \
	    $(shell pkg-config --libs libmodbus 2>/dev/null) -lpthread

# The include path a file in folder F is compiled with (tests/layers).
.PHONY: print-inc
print-inc:
	@echo $(call inc_of,$(F))

.PHONY: all deps check bench demo clean
all: $(BUILD)/plain/libfkfcore.a $(plain_UNIT_BIN) $(san_UNIT_BIN) $(REF_BIN) \
     $(DAEMON_BIN) $(TOOL_BIN) $(HARNESS_BIN) $(FUZZ_BIN)

deps:
	@tools/deps.sh $(BUILD)

VENV_PY := $(BUILD)/venv/bin/python

# The builds make check, demo and bench start run one job per core: every
# target names what it needs (a fresh clone builds with -j), and on CI's
# 2 cores it halves the build.  JOBS=1 builds one thing at a time.
JOBS ?= $(shell nproc 2>/dev/null || echo 1)

check: deps
	@$(MAKE) --no-print-directory -j$(JOBS) all
	@tools/run-tests.sh $(BUILD)

demo: deps
	@$(MAKE) --no-print-directory -j$(JOBS) $(BUILD)/plain/fkfd $(BUILD)/plain/tools/plantsim
	@$(VENV_PY) tools/demo.py --build $(BUILD) $(DEMO_ARGS)

# ---- installing ----------------------------------------------------------
# The version, in one place: main.c's FKFD_VERSION (fkfd -V, the man pages,
# the Debian package).
VERSION := $(shell sed -n 's/^\#define FKFD_VERSION "\(.*\)"$$/\1/p' src/app/main.c)

# Man pages: fkfd(8) and fkfd-spy(1) written by hand (man/), with the
# version put in; fkfd.conf(5) printed by fkfd from its key tables.
MAN_SRC   := $(wildcard man/*.[0-9])
MAN_PAGES := $(MAN_SRC:man/%=$(BUILD)/man/%) $(BUILD)/man/fkfd.conf.5
$(BUILD)/man/fkfd.conf.5: $(BUILD)/plain/fkfd
	@mkdir -p $(@D)
	$(BUILD)/plain/fkfd --keys=man > $@.tmp && mv $@.tmp $@
$(BUILD)/man/%: man/% src/app/main.c
	@mkdir -p $(@D)
	sed '/^\.TH /s/ "fkfd" / "fkfd $(VERSION)" /' $< > $@

# The installed configuration: conf/fkfd.conf (every key) as a template
# fkfd refuses to run until it is edited (template = true;).
TEMPLATE := $(BUILD)/fkfd.conf.template
$(TEMPLATE): conf/fkfd.conf conf/template.sed
	@mkdir -p $(@D)
	sed -f conf/template.sed conf/fkfd.conf > $@.tmp
	@grep -q '^template = true;$$' $@.tmp || { echo "$@: no template line"; exit 1; }
	mv $@.tmp $@

# The units, their paths following PREFIX and SYSCONFDIR.
UNITS := $(wildcard systemd/fkfd.service systemd/fkfd.socket)
.PHONY: man template units
man: $(MAN_PAGES)
template: $(TEMPLATE)
all: $(MAN_PAGES) $(TEMPLATE)

PREFIX ?= /usr/local
SBINDIR ?= $(PREFIX)/sbin
BINDIR ?= $(PREFIX)/bin
DATADIR ?= $(PREFIX)/share
MANDIR ?= $(DATADIR)/man
DOCDIR ?= $(DATADIR)/doc/fkfd
SYSCONFDIR ?= /etc
UNITDIR ?= /etc/systemd/system
UNIT_SED := s|/usr/local/bin|$(SBINDIR)|g; s|/usr/local/share/doc/fkfd|$(DOCDIR)|g; \
            s|/usr/local/|$(PREFIX)/|g; s|/etc/fkfd/|$(SYSCONFDIR)/fkfd/|g
units: $(UNITS)
	@mkdir -p $(BUILD)/units
	@for u in $(UNITS); do sed '$(UNIT_SED)' $$u > $(BUILD)/units/$${u#systemd/}; done

# What make install puts where, as DIR/FILE pairs (uninstall removes them
# all).  The configuration is installed only where there is none, and
# removed only if still the template.  The LCM types jar only when it
# builds (javac, lcm-gen: make deps).
INSTALLED := $(SBINDIR)/fkfd $(BINDIR)/fkfd-spy \
    $(DATADIR)/fkfd/fkf.lcm $(DATADIR)/fkfd/fkf_types.jar \
    $(MANDIR)/man8/fkfd.8 $(MANDIR)/man5/fkfd.conf.5 $(MANDIR)/man1/fkfd-spy.1 \
    $(DOCDIR)/README.md $(DOCDIR)/fkfd.conf $(DOCDIR)/demo.conf $(DOCDIR)/demo.dbc \
    $(UNITS:systemd/%=$(UNITDIR)/%)
.PHONY: install uninstall
install: $(BUILD)/plain/fkfd $(MAN_PAGES) $(TEMPLATE) units
	install -D -m 755 $(BUILD)/plain/fkfd $(DESTDIR)$(SBINDIR)/fkfd
	sed 's|^INSTALLED_JAR=.*|INSTALLED_JAR=$(DATADIR)/fkfd/fkf_types.jar|' tools/fkfd-spy \
	    > $(BUILD)/fkfd-spy
	install -D -m 755 $(BUILD)/fkfd-spy $(DESTDIR)$(BINDIR)/fkfd-spy
	install -D -m 644 lcm/fkf.lcm $(DESTDIR)$(DATADIR)/fkfd/fkf.lcm
	@if tools/fkfd-spy --build $(BUILD) --jar-only; then \
	    install -D -m 644 $(BUILD)/lcm/fkf_types.jar $(DESTDIR)$(DATADIR)/fkfd/fkf_types.jar; \
	else echo "install: no LCM types jar (make deps installs lcm-gen and javac)"; fi
	install -D -m 644 $(BUILD)/man/fkfd.8 $(DESTDIR)$(MANDIR)/man8/fkfd.8
	install -D -m 644 $(BUILD)/man/fkfd.conf.5 $(DESTDIR)$(MANDIR)/man5/fkfd.conf.5
	install -D -m 644 $(BUILD)/man/fkfd-spy.1 $(DESTDIR)$(MANDIR)/man1/fkfd-spy.1
	install -D -m 644 README.md $(DESTDIR)$(DOCDIR)/README.md
	install -D -m 644 conf/fkfd.conf $(DESTDIR)$(DOCDIR)/fkfd.conf
	install -D -m 644 conf/demo.conf $(DESTDIR)$(DOCDIR)/demo.conf
	install -D -m 644 conf/demo.dbc $(DESTDIR)$(DOCDIR)/demo.dbc
	@if [ -e $(DESTDIR)$(SYSCONFDIR)/fkfd/fkfd.conf ]; then \
	    echo "install: keeping $(DESTDIR)$(SYSCONFDIR)/fkfd/fkfd.conf"; else \
	    echo "install -D -m 644 $(TEMPLATE) $(DESTDIR)$(SYSCONFDIR)/fkfd/fkfd.conf"; \
	    install -D -m 644 $(TEMPLATE) $(DESTDIR)$(SYSCONFDIR)/fkfd/fkfd.conf; fi
	@for u in $(UNITS); do u=$${u#systemd/}; \
	    echo "install -D -m 644 $(BUILD)/units/$$u $(DESTDIR)$(UNITDIR)/$$u"; \
	    install -D -m 644 $(BUILD)/units/$$u $(DESTDIR)$(UNITDIR)/$$u || exit 1; done

# Removes what install put there, and fkfd's own folders if empty (under a
# DESTDIR every folder left empty).  An edited configuration stays, named.
uninstall: $(TEMPLATE)
	rm -f $(addprefix $(DESTDIR),$(INSTALLED))
	@c=$(DESTDIR)$(SYSCONFDIR)/fkfd/fkfd.conf; \
	if [ -e $$c ] && ! cmp -s $$c $(TEMPLATE); then echo "uninstall: keeping $$c (edited)"; \
	else rm -f $$c; fi
	@for d in $(DATADIR)/fkfd $(DOCDIR) $(SYSCONFDIR)/fkfd; do \
	    rmdir $(DESTDIR)$$d 2>/dev/null || true; done
ifneq ($(DESTDIR),)
	@for d in $(sort $(dir $(addprefix $(DESTDIR),$(INSTALLED)))); do \
	    while [ "$$d" != "$(DESTDIR)/" ] && [ "$$d" != "/" ] && [ "$$d" != "./" ] && \
	          { [ ! -e "$$d" ] || rmdir "$$d" 2>/dev/null; }; do d=$$(dirname "$$d")/; done; done
endif

# ---- the Debian package ----------------------------------------------------
# dpkg-buildpackage (debhelper, debian/) in a copy of the tree under
# $(BUILD)/deb, so that the tree stays clean; the changelog, and so the
# package's version, is written there from VERSION.  Then lintian, which
# fails it on any error.  Packages: tools/deps.sh --deb (make deb-deps).
DEB_DIR  := $(BUILD)/deb
DEB_SRC  := $(DEB_DIR)/fkfd-$(VERSION)
DEB_ARCH  = $(shell dpkg --print-architecture)
DEB_MAINT := $(shell sed -n 's/^Maintainer: //p' debian/control)
DEB_DATE  = $(shell git log -1 --format=%aD 2>/dev/null || date -R)
.PHONY: deb deb-deps
deb-deps:
	@tools/deps.sh --deb $(BUILD)
deb: deb-deps
	rm -rf $(DEB_DIR)
	@mkdir -p $(DEB_SRC)
	tar -c --exclude=./build --exclude=./.git --exclude=__pycache__ --exclude=.pytest_cache . \
	    | tar -x -C $(DEB_SRC)
	printf '%s\n' "fkfd ($(VERSION)) unstable; urgency=medium" "" \
	    "  * fkfd $(VERSION), built by make deb (FKFD_VERSION in src/app/main.c)." "" \
	    " -- $(DEB_MAINT)  $(DEB_DATE)" > $(DEB_SRC)/debian/changelog
	@# a clean environment: none of this make's variables (BUILD, PREFIX, ...)
	cd $(DEB_SRC) && env -u MAKEFLAGS -u MFLAGS -u MAKELEVEL -u BUILD -u DESTDIR -u PREFIX \
	    dpkg-buildpackage -us -uc -b -j2
	lintian -I --fail-on error $(DEB_DIR)/fkfd_$(VERSION)_$(DEB_ARCH).changes
	@ls -1 $(DEB_DIR)/*.deb

# deps first, then a sub-make: the compiler flags come from pkg-config,
# which only knows the libraries once deps has installed them
# (README, "Benchmark"): the core's tables and plot, then the daemon's.
bench: deps
	@$(MAKE) --no-print-directory -j$(JOBS) $(BENCH_BIN) $(BENCH_ISA_BIN) $(PEAK_BIN) $(BENCH_C_BIN) \
	    $(BUILD)/plain/fkfd $(BUILD)/plain/tools/plantsim $(SOAK_SHIM)
	@mkdir -p $(BUILD)/bench
	$(BUILD)/bench/bench/core_bench $(BUILD)/bench $(BENCH_ARGS) $(PEAK_BIN:%=--peak-bin %)
	@for v in $(ISA_VARIANTS); do for s in 128 512; do \
	    echo "core_bench built for x86-64-$$v, its FKF core the same (n = 16, $$s sensors):"; \
	    $(BUILD)/bench/core_bench_$$v $(BUILD)/bench/isa-$$v-$$s --only 16,$$s $(BENCH_ARGS) \
	        > $(BUILD)/bench/isa-$$v-$$s.txt 2>&1; \
	    grep -E "unsupported|^ 16 +$$s +600 |TARGET dense/fkf .* sensors=$$s " $(BUILD)/bench/isa-$$v-$$s.txt \
	        | sed "s/^/  x86-64-$$v: /"; done; done
	$(VENV_PY) bench/daemon_bench.py --build $(BUILD) --out $(BUILD)/bench $(BENCH_ARGS)

# ---- soak (tools/soak.py): fkfd on 1 ms blocks against the simulated
# plant for SOAK_SECONDS, its heap allocations counted per thread by an
# LD_PRELOAD library (tools/soak/alloccount.c); make check runs one minute
# of it (tests/integration/test_soak.py).  SOAK_ARGS: more options.
SOAK_SHIM := $(BUILD)/plain/tools/soak/alloccount.so
SOAK_SECONDS ?= 600
$(SOAK_SHIM): tools/soak/alloccount.c
	@mkdir -p $(@D)
	$(CC) $(ALL_CFLAGS) -fPIC -shared -o $@ $<
all: $(SOAK_SHIM)
.PHONY: soak
soak: deps
	@$(MAKE) --no-print-directory $(BUILD)/plain/fkfd $(BUILD)/plain/tools/plantsim $(SOAK_SHIM)
	@$(VENV_PY) tools/soak.py --build $(BUILD) --duration $(SOAK_SECONDS) $(SOAK_ARGS)

# lcm-spy with fkfd's types: the types jar $(BUILD)/lcm/fkf_types.jar, and
# lcm-spy itself (tools/fkfd-spy; SPY_ARGS="--lcm-url=URL")
.PHONY: lcm-jar spy
lcm-jar:
	@tools/fkfd-spy --build $(BUILD) --jar-only
spy:
	@tools/fkfd-spy --build $(BUILD) $(SPY_ARGS)

clean:
	rm -rf $(BUILD)

-include $(shell find $(BUILD) -name '*.d' 2>/dev/null)
