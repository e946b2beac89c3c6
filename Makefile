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

.PHONY: all deps venv gen firmware firmware-m4 test test-c test-py test-realtime fuzz bench bench-deps benchmarks mutation clean lint

all: venv gen firmware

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
gen: $(GEN_PY)/pivot_mavlink.py $(GEN_PY)/pivot.dbc
$(GEN_PY)/pivot_mavlink.py: protocol/pivot.xml protocol/gen.py $(VENV)/.stamp
	$(VPY) protocol/gen.py python $(GEN_PY) > /dev/null
	$(VPY) -m compileall -q $(GEN_PY)
$(GEN_PY)/pivot.dbc: protocol/pivot.dbc $(GEN_PY)/pivot_mavlink.py
	cp protocol/pivot.dbc $@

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

test: all firmware-m4 lint test-c test-py test-realtime fuzz

test-c: firmware
	cd $(BUILD) && ctest --output-on-failure -j$(JOBS)

test-py: all
	$(VPY) -m pytest -n $(JOBS) -q -m "not realtime"

# real-time runs measure their own deadlines: alone, not beside the xdist workers
test-realtime: all
	$(VPY) -m pytest -q -m realtime

# libFuzzer (clang, ASan + UBSan) on the MAVLink input path and the CAN handler,
# FUZZ_SECONDS each, from the committed corpus; any finding fails.
FUZZ_SECONDS ?= 30
FUZZ_BUILD := build-fuzz
fuzz: $(BUILD)/.deps $(VENV)/.stamp
	@test -f $(FUZZ_BUILD)/CMakeCache.txt || CC=clang cmake -S firmware -B $(FUZZ_BUILD) -DPIVOT_FUZZ=ON -DPIVOT_PYTHON=$(abspath $(VPY)) > /dev/null
	cmake --build $(FUZZ_BUILD) -j$(JOBS) --target fuzz_mavlink fuzz_can
	@for t in mavlink can; do \
	  work=$$(mktemp -d); \
	  echo "fuzz_$$t: $(FUZZ_SECONDS) s"; \
	  $(FUZZ_BUILD)/fuzz_$$t -max_total_time=$(FUZZ_SECONDS) -print_final_stats=1 -artifact_prefix=$(FUZZ_BUILD)/ \
	    $$work firmware/tests/fuzz/corpus_$$t > $(FUZZ_BUILD)/fuzz_$$t.log 2>&1 \
	    || { tail -40 $(FUZZ_BUILD)/fuzz_$$t.log; rm -rf $$work; exit 1; }; \
	  grep -E "stat::number_of_executed_units|Done" $(FUZZ_BUILD)/fuzz_$$t.log | tail -2; \
	  rm -rf $$work; \
	done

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

lint: venv
	$(VENV)/bin/ruff check rig tests bench

clean:
	rm -rf $(BUILD) $(BUILD_M4) $(GEN_PY) out
