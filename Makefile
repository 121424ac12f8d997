# One command sets up and tests everything on a fresh machine: `make test`.
# `make demo` runs the main job on the shipped defaults.
SHELL := /bin/bash
CARGO ?= cargo
VENV := .venv
PY := $(VENV)/bin/python

.PHONY: test demo rust-test rust-lint toolchain bench clean

toolchain:
	@command -v $(CARGO) >/dev/null || { echo "cargo not found: install Rust (rustup) first"; exit 1; }
	@$(CARGO) --version
	@rustc --version

rust-lint: toolchain
	$(CARGO) fmt --all -- --check
	$(CARGO) clippy --workspace --release --all-targets -- -D warnings

rust-test: toolchain
	$(CARGO) build --workspace --release --all-targets
	$(CARGO) test --workspace --release

test: rust-lint rust-test
	@echo "all tests passed"

demo: toolchain
	$(CARGO) run --release -p vlpr-sim --example expert -- --anatomy coronary --target all --trials 3 --seed 1 --episodes --frames out/demo
	$(CARGO) run --release -p vlpr-sim --example expert -- --anatomy carotid --target all --trials 3 --seed 1 --episodes --frames out/demo
	$(CARGO) run --release -p vlpr-sim --example expert -- --anatomy renal --target all --trials 3 --seed 1 --episodes --frames out/demo
	@echo "frames written under out/demo"

bench: toolchain
	$(CARGO) run --release -p vlpr-sim --example throughput -- --anatomy coronary --model cosserat --envs 1 --steps 2000

clean:
	$(CARGO) clean
	rm -rf $(VENV) out
