# Two commands do all set-up on a fresh machine: `make demo` and `make test`.
# Every step is guarded by a stamp file, so a second run with nothing changed reinstalls nothing.

PYTHON  ?= python3.11
VENV    := .venv
PY      := $(VENV)/bin/python
STAMPS  := $(VENV)/.stamps
# Shared libraries the bpy wheel links against (Blender as a module, headless).
# chromium: the test that opens the validation report in a real browser.
DEB_PKGS := libx11-6 libxrender1 libxfixes3 libxi6 libxkbcommon0 libxext6 libsm6 libgl1 chromium
DEB_BENCH := libusb-1.0-0
RUST_SRC := $(shell find rust_core/src -name '*.rs') Cargo.toml rust_core/Cargo.toml

export OPENCV_IO_ENABLE_OPENEXR := 1

.PHONY: setup demo test lint test-rust test-py bench bench-deps fuzz fuzz-deps clean

setup: $(STAMPS)/ext

$(STAMPS)/debian:
	@missing=""; for p in $(DEB_PKGS); do \
	  dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q "install ok installed" || missing="$$missing $$p"; \
	done; \
	if [ -n "$$missing" ]; then \
	  echo "installing Debian packages:$$missing"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing; \
	fi
	@mkdir -p $(STAMPS) && touch $@

$(VENV)/bin/python:
	$(PYTHON) -m venv $(VENV)

# The lock is complete (every package pinned, dependencies included), so pip installs exactly it
# (--no-deps): that keeps out triton, torch's GPU kernel compiler (1 GB), which nothing here uses on CPU.
# No wheel cache: CI's disk once ran out with ~3.5 GB of cached wheels beside the 6 GB they unpack to.
$(STAMPS)/deps: requirements.lock $(STAMPS)/debian | $(VENV)/bin/python
	$(PY) -m pip install --quiet --no-cache-dir --upgrade pip==25.3
	$(PY) -m pip install --quiet --no-cache-dir --no-deps -r requirements.lock
	@# Both wheels are the `cv2` package: a venv from before contrib must lose the plain one, then
	@# contrib goes in again over whatever files the plain one's removal took with it.
	@if $(PY) -m pip show -q opencv-python-headless 2>/dev/null; then 	  $(PY) -m pip uninstall --quiet -y opencv-python-headless && 	  $(PY) -m pip install --quiet --no-cache-dir --no-deps --force-reinstall 	    $$(grep '^opencv-contrib-python-headless==' requirements.lock); fi
	@mkdir -p $(STAMPS) && touch $@

# The Rust extension in release mode, and the Python packages in editable mode.
# PIP_NO_DEPS: maturin pip-installs the project's dependencies, which would resolve torch's again
# and bring triton back; the lock has installed them all already.
$(STAMPS)/ext: $(STAMPS)/deps $(RUST_SRC) pyproject.toml
	PIP_NO_DEPS=1 PIP_NO_CACHE_DIR=1 VIRTUAL_ENV=$(abspath $(VENV)) $(VENV)/bin/maturin develop --release --quiet
	@touch $@

lint: $(STAMPS)/ext
	$(VENV)/bin/ruff check binsight tests bench
	$(VENV)/bin/lint-imports
	$(PY) -m mypy.stubtest rust_core --allowlist rust_core.stubtest-allowlist
	cargo fmt --all -- --check
	cargo clippy --all-targets --features fuzzing -- -D warnings
	cargo clippy --features python -- -D warnings

# --features fuzzing: also replays the committed fuzz corpora (rust_core/tests/fuzz_corpora.rs) on stable.
test-rust:
	cargo test -p rust_core --features fuzzing

test-py: $(STAMPS)/ext
	$(PY) -m pytest -q

test: lint test-rust test-py

demo: $(STAMPS)/ext
	$(VENV)/bin/binsight demo --config configs/demo.yaml --out out/demo

bench-deps: $(STAMPS)/ext
	@for p in $(DEB_BENCH); do \
	  dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q "install ok installed" || \
	  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$p); \
	done
	$(PY) -m pip install --quiet --no-cache-dir "open3d==0.20.0" "small-gicp==1.0.1"

# bench_paper first writes the dataset that the depth benchmarks read, its last network (the recipe's
# third fine-tune) and that network's validation report.
BENCH_DATA := out/bench_paper/bracket/data
BENCH_RUN := out/bench_paper/bracket/run_ft3
BENCH_REPORT := out/bench_paper/bracket/report
bench: bench-deps
	@for b in bench_trainer bench_icp bench_fusion bench_generate bench_paper; do \
	  echo "== bench/$$b.py"; $(PY) bench/$$b.py || exit 1; done
	@echo "== bench/bench_depth_floor.py --data $(BENCH_DATA) --offset 2 3 --offset 4 8"
	@$(PY) bench/bench_depth_floor.py --data $(BENCH_DATA) --offset 2 3 --offset 4 8
	@echo "== bench/bench_stereo.py --data $(BENCH_DATA)"
	@$(PY) bench/bench_stereo.py --data $(BENCH_DATA)
	@echo "== bench/bench_flips.py --data $(BENCH_DATA) --run $(BENCH_RUN) --report $(BENCH_REPORT)"
	@$(PY) bench/bench_flips.py --data $(BENCH_DATA) --run $(BENCH_RUN) --report $(BENCH_REPORT) \
	  --config configs/bench_paper.yaml

fuzz-deps:
	@command -v cargo-fuzz >/dev/null || cargo install --locked cargo-fuzz --version 0.13.2

# Grows the committed corpora; FUZZ_SECONDS per target (libFuzzer on the nightly toolchain).
FUZZ_SECONDS ?= 240
fuzz: fuzz-deps
	$(PY) bench/bench_fuzz.py --seconds $(FUZZ_SECONDS)

clean:
	rm -rf $(VENV) target out
