# Two entry points (see the README): `make reproduce` and `make test`. Both create the virtual
# environment and build the extension on first use.
VENV ?= .venv
PY := $(VENV)/bin/python
OUT ?= out
# The tests solve thousands of 4×4 problems with SciPy: one BLAS thread is much faster there.
export OPENBLAS_NUM_THREADS ?= 1
SOURCES := pyproject.toml Cargo.toml $(shell find crates python -name '*.rs' -o -name 'Cargo.toml' 2>/dev/null)

.PHONY: reproduce test compare

$(VENV)/.installed: $(SOURCES)
	python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	rm -f python/exohinf/_exohinf*.so  # a stale build would shadow the fresh one
	$(PY) -m pip install -q -e ".[test,compare]"
	touch $@

reproduce: $(VENV)/.installed
	$(VENV)/bin/exohinf reproduce --out $(OUT)

# The release run includes tests/no_panic.rs, the link-time proof that the real-time path has
# no panic branch (it needs optimized code); the debug run checks the clamped indexing's asserts.
# same-bits.sh: the portable x86-64 build and the build for this machine's CPU (-C target-cpu=native)
# compute the bits of the default x86-64-v3 build (a fingerprint of closed-loop runs and Riccati
# solves; two more release builds).
# stubtest: the hand-written stubs python/exohinf/_exohinf.pyi against the built extension;
# mypy: the package, tests and benches against those stubs (seconds each; before the long pytest run).
test: $(VENV)/.installed
	cargo test --workspace --release
	cargo test -p exo-core --lib --test properties  # debug build: the index assertions of riccati/dense.rs
	scripts/same-bits.sh
	$(PY) -m mypy.stubtest exohinf._exohinf
	$(PY) -m mypy
	$(PY) -m pytest

# The full comparison report (500 Monte Carlo plants per condition; long on 2 cores).
compare: $(VENV)/.installed
	$(VENV)/bin/exohinf compare --out $(OUT)/compare
