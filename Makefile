# gtau: geometry -> codegen (SymPy) -> templates -> generated/ -> gtau_runtime -> users.
# Every target creates the project's virtual environment (.venv) first if needed.

PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
GEOMETRY ?= geometry/gantry_tau.toml

.PHONY: all venv generate c-library check-generated test bench demo identify-demo sim-demo lint clean

all: generate test

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $@

venv: $(VENV)/.installed

## generate: regenerate generated/<geometry>/ from $(GEOMETRY) and templates/ (skipped when up to date), then build its native modules
generate: venv
	$(VENV)/bin/gtau generate --geometry $(GEOMETRY) $(if $(FORCE),--force)

## c-library: C libraries of $(GEOMETRY) to link (shared, static, headers, CMake and pkg-config files) in build/c-library/<geometry>/
c-library: venv
	$(VENV)/bin/gtau build-c --geometry $(GEOMETRY) --out build/c-library/$(basename $(notdir $(GEOMETRY)))

## check-generated: regenerate into a temporary folder and diff with generated/ (non-zero when stale)
check-generated: venv
	$(PY) -m codegen check

## test: the test suite
test: venv
	$(PY) -m pytest

## bench: speed figures (medians over repeated runs, ratios to baselines run in the same process)
bench: venv
	$(PY) bench/bench.py

## demo: inverse kinematics and dynamics along the thesis's multisine; summary and a PNG plot
demo: venv
	$(PY) examples/demo.py

## identify-demo: identification on synthetic data, the thesis's way and the toolkit's; Markdown report
identify-demo: venv
	$(PY) examples/identify_demo.py

## sim-demo: computed-torque control of the simulated machine with a ±10 % model; tracking-error plot
sim-demo: venv
	$(PY) examples/sim_demo.py

## lint: ruff (lint and format) on all the Python, then mypy on codegen/ and src/ (configured in pyproject.toml)
lint: venv
	$(PY) -m ruff check codegen src tests bench examples
	$(PY) -m ruff format --check codegen src tests bench examples
	$(PY) -m mypy

clean:
	rm -rf build .pytest_cache
