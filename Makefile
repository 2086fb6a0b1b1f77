# fkfd - the one build.  GNU make, no autotools.
#
#   make            build everything (build/)
#   make deps       install what the build and tests need (Debian 12, root)
#   make check      deps, build, every test (also under ASan+UBSan)
#   make bench      core benchmark table -> build/bench/core.csv
#   make clean

BUILD    ?= build
CC       ?= cc
CXX      ?= c++
PYTHON   ?= python3
PKGS     := eigen3

# Eigen's level-3 kernels (GEMM, TRSM, LLT) take their cache-blocking buffers
# with alloca up to this size, with malloc above it.  4 MiB keeps fkf_step
# free of heap allocation up to about m = 1000 calibration parameters while
# staying well inside an 8 MiB thread stack (README, "Memory").
EIGEN_DEFS := -DEIGEN_STACK_ALLOCATION_LIMIT=4194304 -DEIGEN_MPL2_ONLY

WARN     := -Wall -Wextra -Werror
CFLAGS   ?= -O2 -g
CXXFLAGS ?= -O2 -g
ALL_CFLAGS   = -std=c11 -D_GNU_SOURCE $(WARN) $(CFLAGS) -Icore
ALL_CXXFLAGS = -std=c++17 $(WARN) $(CXXFLAGS) -Icore $(EIGEN_DEFS) \
               $(shell pkg-config --cflags $(PKGS) 2>/dev/null)
LDLIBS   = -lstdc++ -lm

SAN_FLAGS := -fsanitize=address,undefined -fno-omit-frame-pointer \
             -fno-sanitize-recover=all

CORE_SRC := $(wildcard core/*.cpp)
UNIT_SRC := $(wildcard tests/unit/test_*.c) $(wildcard tests/unit/test_*.cpp)
UNIT_SUP := $(filter-out $(UNIT_SRC),$(wildcard tests/unit/*.c))
REF_SRC  := $(wildcard tests/ref/*.c)
BENCH_SRC:= $(wildcard bench/*.cpp)

# Two flavours of every object: plain and sanitized.
define flavour
$(1)_CORE_OBJ := $$(CORE_SRC:%.cpp=$(BUILD)/$(1)/%.o)
$(1)_SUP_OBJ  := $$(UNIT_SUP:%.c=$(BUILD)/$(1)/%.o)
$(1)_UNIT_BIN := $$(basename $$(patsubst %,$(BUILD)/$(1)/%,$$(filter-out $(3),$$(UNIT_SRC))))

$(BUILD)/$(1)/libfkfcore.a: $$($(1)_CORE_OBJ)
	@mkdir -p $$(@D)
	$$(AR) rcs $$@ $$^

$(BUILD)/$(1)/%.o: %.cpp
	@mkdir -p $$(@D)
	$$(CXX) $$(ALL_CXXFLAGS) $(2) -MMD -MP -c -o $$@ $$<

$(BUILD)/$(1)/%.o: %.c
	@mkdir -p $$(@D)
	$$(CC) $$(ALL_CFLAGS) $(2) -MMD -MP -c -o $$@ $$<

$(BUILD)/$(1)/tests/unit/%: $(BUILD)/$(1)/tests/unit/%.o $$($(1)_SUP_OBJ) $(BUILD)/$(1)/libfkfcore.a
	$$(CXX) $(2) -o $$@ $$^ $$(LDLIBS)

$(BUILD)/$(1)/tests/ref/%: $(BUILD)/$(1)/tests/ref/%.o $(BUILD)/$(1)/libfkfcore.a
	$$(CXX) $(2) -o $$@ $$^ $$(LDLIBS)
endef

$(eval $(call flavour,plain,))
# The allocation-counting test interposes malloc, as the sanitizers do.
$(eval $(call flavour,san,$(SAN_FLAGS) -DEIGEN_RUNTIME_NO_MALLOC,tests/unit/test_alloc_%))

REF_BIN   := $(basename $(REF_SRC:%=$(BUILD)/plain/%))
BENCH_BIN := $(basename $(BENCH_SRC:%=$(BUILD)/bench/%))

$(BUILD)/bench/bench/%: bench/%.cpp $(BUILD)/plain/libfkfcore.a
	@mkdir -p $(@D)
	$(CXX) $(ALL_CXXFLAGS) -O3 -DNDEBUG -o $@ $< $(BUILD)/plain/libfkfcore.a $(LDLIBS)

.PHONY: all deps check check-unit check-ref bench clean
all: $(BUILD)/plain/libfkfcore.a $(plain_UNIT_BIN) $(san_UNIT_BIN) $(REF_BIN)

deps:
	@tools/deps.sh $(BUILD)

VENV_PY := $(BUILD)/venv/bin/python

check: deps
	@$(MAKE) --no-print-directory all
	@tools/run-tests.sh $(BUILD)

bench: deps $(BENCH_BIN)
	@mkdir -p $(BUILD)/bench
	@for b in $(BENCH_BIN); do $$b $(BUILD)/bench || exit 1; done

clean:
	rm -rf $(BUILD)

-include $(shell find $(BUILD) -name '*.d' 2>/dev/null)
