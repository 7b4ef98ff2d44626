# delaytrack — build, test, demo, bench.
#
# Everything installs into .venv in the repository root; nothing is needed
# beforehand but python3 (>= 3.11: tomllib) and a Rust toolchain (cargo).

PYTHON ?= python3
# bash, so that a recipe's pipe fails when its first command does.
SHELL := /bin/bash
.SHELLFLAGS := -o pipefail -c
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.delaytrack-installed
RUST_SOURCES := $(shell find crates -name '*.rs' -o -name Cargo.toml) Cargo.toml pyproject.toml

# Loopback-only DDS for anything that opens a participant (tests, benches).
export CYCLONEDDS_URI := file://$(CURDIR)/dds/loopback.xml

.PHONY: scenario-keys docs install demo test lint test-rust test-python test-python-parallel fuzz bench bench-deps clean

DEPS := $(VENV)/.deps-installed

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip

# Dependencies: requirements-dev.txt, reinstalled when it changes.
$(DEPS): $(PY) requirements-dev.txt
	$(PY) -m pip install --quiet -r requirements-dev.txt
	touch $(DEPS)

# The extension is built once, in release mode, and only again when a Rust
# source changes; the Python package is installed editable (python/).
$(STAMP): $(DEPS) $(RUST_SOURCES)
	VIRTUAL_ENV=$(CURDIR)/$(VENV) $(VENV)/bin/maturin develop --release --quiet 2>&1 \
		| { grep -v -e '^Requirement already satisfied' -e '^Ignoring .*: markers' || true; }
	touch $(STAMP)

install: $(STAMP)

demo: install
	$(VENV)/bin/delaytrack simulate scenarios/paper.toml --out results --plot
	$(VENV)/bin/delaytrack paper --out results

test: install lint docs test-rust test-python test-secure

# Formatting, lints and types: rustfmt and clippy on the workspace (the
# binding's build script asks PYO3_PYTHON which Python to build for), ruff
# on the Python sources, mypy on the package, and stubtest of _core.pyi
# against the built extension.
lint: install
	cargo fmt --all --check
	PYO3_PYTHON=$(CURDIR)/$(PY) cargo clippy --quiet --release --workspace --all-targets -- -D warnings
	$(VENV)/bin/ruff check python tests bench
	$(VENV)/bin/ruff format --check python tests bench
	$(VENV)/bin/mypy python/delaytrack
	$(PY) -m mypy.stubtest delaytrack._core

# The integration tests are one binary (tests/all), built with the
# test-opt profile (Cargo.toml): optimised, not link-time optimised. The
# examples are not built here: clippy --all-targets checks them.
test-rust:
	cargo test --profile test-opt --quiet -p delaytrack-core --lib --tests

# The suite, one test at a time (the real-time tests keep their timing
# bounds only without a neighbour; test-python-parallel below is faster).
test-python: install foxglove-client fastdds-robot dustdds-robot
	$(VENV)/bin/pytest -q

# The suite on two workers (pytest-xdist): at most two real-time DDS tests
# at once (tests/conftest.py's lanes), then the solo ones alone. 10 min 9 s
# against 14 min 40 s serial on this 2-core machine under load; `make test`
# stays serial, since a real-time test beside another misses its timing
# bounds now and then (the platoon column always: hence solo).
test-python-parallel: install foxglove-client fastdds-robot dustdds-robot
	$(VENV)/bin/pytest -q -n 2 --dist loadgroup --no-loadscope-reorder -m "not solo"
	$(VENV)/bin/pytest -q -m solo

# tests/test_live_view.py's client: Foxglove's own (@foxglove/ws-protocol) in
# Node.js, as tests/foxglove_client/package-lock.json pins it; installed again
# only when that file changes.
FOXGLOVE_CLIENT := tests/foxglove_client/node_modules/.package-lock.json

$(FOXGLOVE_CLIENT): tests/foxglove_client/package.json tests/foxglove_client/package-lock.json
	cd tests/foxglove_client && npm ci --no-audit --no-fund
	touch $@

.PHONY: foxglove-client
foxglove-client: $(FOXGLOVE_CLIENT)

# tests/test_fastdds_robot.py's robot: a Fast DDS participant in C++
# (tests/fastdds_robot), built against Debian bookworm's libfastrtps-dev 2.9
# and libfastcdr-dev into tests/fastdds_robot/build/, again only when its
# sources change. The packages (and g++, and iproute2 for the tests' network
# namespace) are installed with apt-get only when missing, as root or through
# sudo. The type support fastddsgen generated is committed beside its IDL.
FASTDDS_ROBOT := tests/fastdds_robot/build/fastdds_robot
FASTDDS_PACKAGES := libfastrtps-dev libfastcdr-dev g++ iproute2
SUDO := $(if $(filter 0,$(shell id -u)),,sudo)

$(FASTDDS_ROBOT): tests/fastdds_robot/fastdds_robot.cpp tests/fastdds_robot/Makefile $(wildcard tests/fastdds_robot/gen/*)
	dpkg -s $(FASTDDS_PACKAGES) >/dev/null 2>&1 || { $(SUDO) apt-get update && $(SUDO) env DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends $(FASTDDS_PACKAGES); }
	$(MAKE) -C tests/fastdds_robot

.PHONY: fastdds-robot
fastdds-robot: $(FASTDDS_ROBOT)

# tests/test_dustdds_robot.py's robot: a Dust DDS 0.16 participant in Rust
# (tests/dustdds_robot), a Cargo project of its own outside the workspace (its
# own Cargo.lock, and its target dir tests/dustdds_robot/target/), built again
# only when its sources change. From a clean target dir: 2 min 41 s on a
# shared 2-core machine under a load of 5, 1 min 34 s of CPU (`time cargo build
# --release --locked --manifest-path ... --target-dir ...`, as below).
DUSTDDS_ROBOT := tests/dustdds_robot/target/release/dustdds-robot

$(DUSTDDS_ROBOT): tests/dustdds_robot/Cargo.toml tests/dustdds_robot/Cargo.lock tests/dustdds_robot/src/main.rs
	nice -n 10 cargo build --release --locked --manifest-path tests/dustdds_robot/Cargo.toml --target-dir tests/dustdds_robot/target
	touch $@

.PHONY: dustdds-robot
dustdds-robot: $(DUSTDDS_ROBOT)

# The property tests of `make test`, each run for minutes instead of a
# bounded number of examples: hypothesis (scenario files and dicts, sweep
# specs and damaged sweep parts, CDR decoders, mutated flight logs) with
# FUZZ_EXAMPLES examples each, proptest (scenario validation, the tracker
# under hostile pose streams) with PROPTEST_CASES cases each. Each prints
# how many cases ran.
FUZZ_EXAMPLES ?= 2000
PROPTEST_CASES ?= 20000
fuzz: install
	PROPTEST_CASES=$(PROPTEST_CASES) cargo test --profile test-opt -p delaytrack-core --test all -- fuzz_ --nocapture
	DELAYTRACK_FUZZ_EXAMPLES=$(FUZZ_EXAMPLES) $(VENV)/bin/pytest -q --hypothesis-show-statistics \
		tests/test_scenario_properties.py tests/test_sweep_properties.py tests/test_cdr_fuzz.py \
		tests/test_log_integrity.py::test_a_mutated_log_gives_its_messages_or_a_log_error \
		"tests/test_sweep_resume.py::test_any_damage_to_the_parts_resumes_to_a_clean_runs_rows"

# The DDE solvers bench/compare_solvers.py races against (bench only).
BENCH_DEPS := $(VENV)/.bench-deps-installed
$(BENCH_DEPS): $(PY)
	$(PY) -m pip install --quiet "jitcdde>=1.8" "sympy>=1.12" "ddeint>=0.3" "scipy>=1.10"
	touch $(BENCH_DEPS)

bench-deps: $(BENCH_DEPS)

bench: install bench-deps
	cargo bench -p delaytrack-core --bench closed_loop
	cargo bench -p delaytrack-core --bench tracker_tick
	$(PY) bench/tracker_tick.py
	$(PY) bench/jitter.py
	$(PY) bench/mujoco_tracking.py
	$(PY) bench/cli_timing.py
	$(PY) bench/stability_map.py
	$(PY) bench/compare_solvers.py
	$(PY) bench/simulate_cost.py
	$(PY) bench/batch_throughput.py
	$(PY) bench/sweep_order.py
	$(PY) bench/references.py
	$(PY) bench/growth.py
	$(PY) bench/node_latency.py
	$(PY) bench/soak.py
	$(PY) bench/log_memory.py
	$(PY) bench/live_view_tick.py

# The documentation site (mkdocs.yml) into site/; warnings are errors.
.PHONY: docs
# docs/scenario.md: the key table, generated from the core's schema.
scenario-keys: install
	$(PY) -c "from delaytrack.scenario import key_page; print(key_page(), end='')" > docs/scenario.md

docs: install
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict --site-dir site
	RUSTDOCFLAGS="-D warnings" cargo doc --quiet --no-deps -p delaytrack-core

# The secure stack (docs/safety.md, "DDS Security"): Debian's Cyclone DDS
# 0.10.2, whose build has the DDS Security plugins the PyPI wheel lacks, and
# the Python binding 0.10.2 built from source against it (CYCLONEDDS_HOME: a
# prefix of links to Debian's include, lib and bin), in a venv of its own,
# .venv-secure, with the package from python/ (the extension make install
# built) and requirements-secure.txt, and its own .venv-secure/bin/delaytrack.
# Not part of make install, which a user without root or Debian can run: the
# rest of the project runs on .venv's binding 11, which the secure stack
# talks to unsecured on the wire. make test installs it (as it installs the
# Fast DDS robot's packages), so that CI runs the secure tests.
SECURE_VENV := .venv-secure
SECURE_STAMP := $(SECURE_VENV)/.secure-installed
SECURE_HOME := $(CURDIR)/$(SECURE_VENV)/cyclonedds-home

.PHONY: install-secure test-secure

$(SECURE_STAMP): requirements-secure.txt | $(STAMP)
	dpkg -s cyclonedds-dev >/dev/null 2>&1 || { $(SUDO) apt-get update && $(SUDO) env DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends cyclonedds-dev; }
	test -x $(SECURE_VENV)/bin/python || $(PYTHON) -m venv $(SECURE_VENV)
	mkdir -p $(SECURE_HOME)
	ln -sfn /usr/include $(SECURE_HOME)/include
	ln -sfn /usr/lib/$$(dpkg-architecture -qDEB_HOST_MULTIARCH 2>/dev/null || gcc -print-multiarch) $(SECURE_HOME)/lib
	ln -sfn /usr/bin $(SECURE_HOME)/bin
	CYCLONEDDS_HOME=$(SECURE_HOME) $(SECURE_VENV)/bin/pip install --quiet --no-binary cyclonedds -r requirements-secure.txt
	echo $(CURDIR)/python > $$($(SECURE_VENV)/bin/python -c "import sysconfig; print(sysconfig.get_paths()['purelib'])")/delaytrack.pth
	printf '#!%s\nimport sys\nfrom delaytrack.cli import main\nsys.exit(main())\n' $(CURDIR)/$(SECURE_VENV)/bin/python > $(SECURE_VENV)/bin/delaytrack
	chmod +x $(SECURE_VENV)/bin/delaytrack
	$(SECURE_VENV)/bin/python -c "from delaytrack.ros.security import has_plugins; assert has_plugins(), 'the binding found no DDS Security plugins'"
	touch $(SECURE_STAMP)

install-secure: $(SECURE_STAMP)

# The DDS tests of the secure stack (tests/test_security_dds.py), loopback only
# (those with the Fast DDS robot in a network namespace of their own).
test-secure: install-secure fastdds-robot
	DELAYTRACK_SECURE_TESTS=1 $(SECURE_VENV)/bin/pytest -q tests/test_security_dds.py

clean:
	rm -rf $(VENV) .venv-secure target results site tests/fastdds_robot/build tests/dustdds_robot/target tests/foxglove_client/node_modules
