# pivotrig: `make bench` and `make test` do all the set-up on a fresh machine.
SHELL := /bin/bash
.DEFAULT_GOAL := all

PYTHON ?= python3
VENV := .venv
VPY := $(VENV)/bin/python
BUILD := build
BUILD_M4 := build-m4
GEN_PY := rig/pivotrig/_generated
JOBS ?= 2
# Debian packages the build and the suite use (installed when missing).
APT_PKGS := cmake gcc make valgrind gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm clang libclang-rt-14-dev
BENCH_SCENARIO ?= scenarios/crab_steps.yaml
BENCH_OUT ?= out/bench

# JUnit XML of the pytest runs; SHARD=K/N runs the K-th of N shards (pivotrig.ci).
JUNIT := out/junit
SHARD ?=
DURATIONS := .test_durations
PYTEST_SHARD := $(if $(SHARD),--pivotrig-shard $(SHARD) --durations-path $(DURATIONS))
# PIVOTRIG_OUT=DIR: scenario and session items write their outputs there (default: pytest's tmp)
PIVOTRIG_OUT ?=
PYTEST_SHARD += $(if $(PIVOTRIG_OUT),--pivotrig-out $(PIVOTRIG_OUT))
# a shard may hold no real-time item (or, with many shards, nothing else): pytest's exit 5
NO_TESTS_OK := $(if $(SHARD),|| [ $$? = 5 ])

.PHONY: all deps venv gen pyc firmware firmware-m4 test test-c test-py test-realtime fuzz fuzz-build \
  durations bench bench-deps benchmarks mutation clean lint

all: venv gen pyc firmware

# --- system packages (root or sudo) -------------------------------------------
deps: $(BUILD)/.deps
$(BUILD)/.deps:
	@missing=""; for p in $(APT_PKGS); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  echo "installing Debian packages:$$missing"; \
	  if [ "$$(id -u)" = 0 ]; then SUDO=""; else SUDO="sudo"; fi; \
	  $$SUDO apt-get update -q && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -q --no-install-recommends $$missing; \
	fi
	@mkdir -p $(BUILD) && touch $@

# --- Python environment ---------------------------------------------------------
venv: $(VENV)/.stamp
$(VENV)/.stamp: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(VPY) -m pip install -q --upgrade pip
	$(VPY) -m pip install -q -e '.[test,live]'
	@touch $@

# --- code generated from protocol/ ----------------------------------------------
# The package's copies (shipped as package data, so pivotrig installs as a wheel); git
# ignores $(GEN_PY): protocol/ stays the one source.
gen: $(GEN_PY)/pivot_mavlink.py $(GEN_PY)/pivot.dbc $(GEN_PY)/pivot_can.json $(VENV)/.pivot-dialect
$(GEN_PY)/pivot_mavlink.py: protocol/pivot.xml protocol/gen.py $(VENV)/.stamp
	$(VPY) protocol/gen.py python $(GEN_PY) > /dev/null
	$(VPY) -m compileall -q $(GEN_PY)
# the same module as pymavlink's own dialect `pivot`, so that pymavlink's tools in the venv
# (mavlogdump.py --dialect pivot, MAVProxy's --dialect pivot) decode the rig's tlogs
$(VENV)/.pivot-dialect: $(GEN_PY)/pivot_mavlink.py
	$(VPY) -m compileall -q "$$($(VPY) protocol/gen.py pymavlink $(GEN_PY)/pivot_mavlink.py)"
	@touch $@
$(GEN_PY)/pivot.dbc: protocol/pivot.dbc $(GEN_PY)/pivot_mavlink.py
	cp protocol/pivot.dbc $@
# the fast codecs' layouts, so that a run need not import cantools (protocol._can_layouts)
$(GEN_PY)/pivot_can.json: $(GEN_PY)/pivot.dbc
	$(VPY) -c 'from pivotrig.protocol import write_can_layouts; write_can_layouts()'

# Bytecode of the rig, as pip writes it for an installed wheel: where
# PYTHONDONTWRITEBYTECODE is set, Python would otherwise compile every rig module at each
# start (~0.15 s of a `pivotrig run`). Only stale files are rewritten; a module edited
# since is compiled in memory as usual, so this is a cache, never a source of truth.
pyc: gen
	$(VPY) -m compileall -q rig/pivotrig

# --- firmware (CMake) -------------------------------------------------------------
firmware: $(BUILD)/.deps $(VENV)/.stamp
	@test -f $(BUILD)/CMakeCache.txt || cmake -S firmware -B $(BUILD) -DPIVOT_PYTHON=$(abspath $(VPY)) -DCMAKE_BUILD_TYPE=RelWithDebInfo > /dev/null
	cmake --build $(BUILD) -j$(JOBS)

# Cortex-M4 images (STM32F405, run under QEMU netduinoplus2): build-m4/pivot-m4.elf, .bin
firmware-m4: $(BUILD)/.deps $(VENV)/.stamp
	@test -f $(BUILD_M4)/CMakeCache.txt || cmake -S firmware -B $(BUILD_M4) -DPIVOT_PYTHON=$(abspath $(VPY)) \
	  -DCMAKE_TOOLCHAIN_FILE=$(abspath firmware/ports/stm32f4/toolchain-arm-none-eabi.cmake) > /dev/null
	cmake --build $(BUILD_M4) -j$(JOBS)

# --- the two commands -------------------------------------------------------------
bench: all
	$(VENV)/bin/pivotrig run $(BENCH_SCENARIO) --out $(BENCH_OUT)

# The C unit tests and the fuzzers are pytest items (tests/firmware/), so that one split
# shards all of it and every result is in $(JUNIT)/. A shard leaves lint out: CI lints
# once, in a job of its own.
test: all firmware-m4 $(if $(SHARD),,lint) fuzz-build test-py test-realtime

test-c: firmware
	cd $(BUILD) && ctest --output-on-failure -j$(JOBS)

test-py: all fuzz-build
	$(VPY) -m pytest -n $(JOBS) -q -m "not realtime" $(PYTEST_SHARD) --junitxml=$(JUNIT)/pytest.xml $(NO_TESTS_OK)

# real-time runs measure their own deadlines: alone, not beside the xdist workers
test-realtime: all
	$(VPY) -m pytest -q -m realtime $(PYTEST_SHARD) --junitxml=$(JUNIT)/realtime.xml $(NO_TESTS_OK)

# Measure every item's duration (pytest-split) into $(DURATIONS), which is committed: the
# shards are split by it. The first run drops items that no longer exist; a failing item
# is measured all the same (and the run goes on to the real-time part).
durations: all firmware-m4 fuzz-build
	-$(VPY) -m pytest -n $(JOBS) -q -m "not realtime" --store-durations --clean-durations --durations-path $(DURATIONS)
	$(VPY) -m pytest -q -m realtime --store-durations --durations-path $(DURATIONS)

# libFuzzer (clang, ASan + UBSan) on the MAVLink input path and the CAN handler,
# FUZZ_SECONDS each, from the committed corpus; any finding fails.
FUZZ_SECONDS ?= 30
export FUZZ_SECONDS
FUZZ_BUILD := build-fuzz
# (the runs themselves are tests/firmware/test_fuzz.py, part of test-py)
fuzz-build: $(BUILD)/.deps $(VENV)/.stamp gen
	@test -f $(FUZZ_BUILD)/CMakeCache.txt || CC=clang cmake -S firmware -B $(FUZZ_BUILD) -DPIVOT_FUZZ=ON -DPIVOT_PYTHON=$(abspath $(VPY)) > /dev/null
	cmake --build $(FUZZ_BUILD) -j$(JOBS) --target fuzz_mavlink fuzz_can

fuzz: fuzz-build
	$(VPY) -m pytest -q -m fuzz tests/firmware/test_fuzz.py

# the benchmarks' own tools (universalmutator for bench/mutation); not part of make test
bench-deps: $(VENV)/.bench-stamp
$(VENV)/.bench-stamp: $(VENV)/.stamp pyproject.toml
	$(VPY) -m pip install -q -e '.[test,live,bench]'
	@touch $@

# mutation testing of firmware/core/ (MUTANTS=N, SEED=, REF=): minutes to hours
mutation: all bench-deps
	bench/mutation

benchmarks: all bench-deps
	@for b in bench/*; do [ -x "$$b" ] && echo "== $$b" && "$$b"; done

# actionlint (a Go tool) checks the CI workflow; built from the Go module proxy at a pinned
# version into .tools/ on first use.
ACTIONLINT_VERSION := v1.7.12
GO ?= $(or $(shell command -v go),/usr/local/go/bin/go)
TOOLS := .tools
$(TOOLS)/actionlint:
	GOBIN=$(abspath $(TOOLS)) $(GO) install github.com/rhysd/actionlint/cmd/actionlint@$(ACTIONLINT_VERSION)

lint: venv $(TOOLS)/actionlint
	$(VENV)/bin/ruff check rig tests bench
	$(TOOLS)/actionlint .github/workflows/ci.yml

clean:
	rm -rf $(BUILD) $(BUILD_M4) $(GEN_PY) out
