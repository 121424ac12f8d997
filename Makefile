# One command sets up and tests everything on a fresh machine: `make test`.
# `make demo` runs the main job on the shipped defaults.
SHELL := /bin/bash
CARGO ?= cargo
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
DEPS_STAMP := $(VENV)/.deps-stamp

# Python side (py/vlpr_bridge, tests/python). `make test` creates .venv/ from scratch, installs
# requirements-dev.txt into it and builds the native module with `maturin develop --release`.
# torch decision: the CPU-only torch index is not reachable from these machines (only PyPI is), so
# torch comes from PyPI as its CUDA build with the nvidia-* wheels: `pip install torch` alone took
# 73 s and 5.3 GB from an empty pip cache here; the whole requirements-dev.txt 2 min 6 s. A
# `--no-deps` torch without the nvidia wheels does not import (libcudart/libcublasLt missing), so
# there is no smaller install. Disk: the install runs with `--no-cache-dir`, so pip does not keep a
# second copy of the ~3 GB of wheels in ~/.cache/pip (CI ran out of disk there once, after the Rust
# build); a rebuilt venv downloads them again (about 2 minutes here).

.PHONY: test demo demo-expert rust-build rust-test rust-lint toolchain bench clean venv py-develop py-stubtest py-test py-bench

toolchain:
	@command -v $(CARGO) >/dev/null || { echo "cargo not found: install Rust (rustup) first"; exit 1; }
	@$(CARGO) --version
	@rustc --version

rust-lint: toolchain
	$(CARGO) fmt --all -- --check
	$(CARGO) clippy --workspace --release --all-targets -- -D warnings

rust-test: rust-build
	$(CARGO) test --workspace --release

$(DEPS_STAMP): requirements-dev.txt
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --no-cache-dir -r requirements-dev.txt
	touch $@

venv: $(DEPS_STAMP)

py-develop: venv toolchain
	VIRTUAL_ENV=$(abspath $(VENV)) PATH="$(abspath $(VENV))/bin:$$PATH" $(VENV)/bin/maturin develop --release -m py/vlpr_bridge/Cargo.toml

py-stubtest: py-develop
	$(PY) -m mypy.stubtest vlpr_bridge._native

py-test: py-develop
	$(PY) -m pytest tests/python

py-bench: py-develop
	$(PY) -m vlpr_bridge.bench --envs 16 --steps 5000

# The venv first (its install needs the most scratch disk, so it runs before target/ fills), then
# the Rust tests, then the Python suite (which includes the stub check).
test: venv rust-lint rust-test py-test
	@echo "all tests passed"

# `demo`, `demo-expert` and `bench` build exactly what `rust-test` builds (`--workspace --release
# --all-targets`, so the features resolve the same way and a tested tree recompiles nothing) and run
# the example binaries from target/release/examples. `cargo run -p <crate>` would resolve features for
# that package alone and recompile about 20 crates (4 minutes on a built tree).
EXAMPLES := target/release/examples

rust-build: toolchain
	$(CARGO) build --workspace --release --all-targets

# The main job: the deployed loop (twin and daemon over iceoryx2) of the shipped Mixed policy on the
# three reference anatomies, with perception state; MCAP logs under out/demo/, summaries printed.
DEMO_POLICY := policies/sac-oracle-mixed/policy.safetensors
demo: rust-build
	@mkdir -p out/demo
	set -o pipefail; for a in coronary carotid renal; do \
	  $(EXAMPLES)/deploy --policy $(DEMO_POLICY) --anatomy $$a --target all --trials 1 --seed 1 --state perception --mcap-dir out/demo --json | tail -n 1 || exit 1; \
	done
	@echo "MCAP logs written under out/demo (open them in Foxglove, or: python -m vlpr_bridge.plots run --mcap FILE)"

# The scripted expert in the simulator, with PNG frames.
demo-expert: rust-build
	$(EXAMPLES)/expert --anatomy coronary --target all --trials 3 --seed 1 --episodes --frames out/demo-expert
	$(EXAMPLES)/expert --anatomy carotid --target all --trials 3 --seed 1 --episodes --frames out/demo-expert
	$(EXAMPLES)/expert --anatomy renal --target all --trials 3 --seed 1 --episodes --frames out/demo-expert
	@echo "frames written under out/demo-expert"

bench: rust-build
	$(EXAMPLES)/throughput --anatomy coronary --model cosserat --envs 1 --steps 2000

clean:
	$(CARGO) clean
	rm -rf $(VENV) out
