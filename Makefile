# Two commands on a fresh machine: `make demo` and `make test`. Each makes the
# virtual environment .venv and installs the project with what it needs.
# The interpreter the venv is made from (`make PYTHON=...` chooses another): the
# distribution's /usr/bin/python3 where it is 3.11 or newer, else python3 on the PATH.
# Debian builds its CPython with PGO and LTO and links libpython into the executable;
# pyenv's default build (python3 on this VM's PATH) does neither, and the lockstep bench
# runs about a tenth slower on it (README, "Performance": "The interpreter").
SYSTEM_PYTHON := /usr/bin/python3
ifeq ($(origin PYTHON),undefined)  # decided once (a recursive ?= would ask at each use)
PYTHON := $(if $(shell $(SYSTEM_PYTHON) -c 'import sys; assert sys.version_info >= (3, 11)' \
	2>/dev/null && echo yes),$(SYSTEM_PYTHON),python3)
endif
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
OUT ?= out

.PHONY: test test-slow fuzz lint lock demo bench bench-scale bench-workers bench-instructions bench-parts campaign-demo clean

# the versions in constraints.txt (make lock rewrites it), so that a fresh machine
# installs what the baselines were written with
# a venv made from another interpreter than PYTHON (pyvenv.cfg's executable) is made
# again, from scratch
PYTHON_EXE := $(shell $(PYTHON) -c 'import os, sys; print(os.path.realpath(sys.executable))' \
	2>/dev/null)
VENV_EXE := $(shell sed -n 's/^executable = //p' $(VENV)/pyvenv.cfg 2>/dev/null)
REMAKE_VENV := $(if $(and $(PYTHON_EXE),$(VENV_EXE)),$(if $(filter-out $(PYTHON_EXE),$(VENV_EXE)),remake-venv))
.PHONY: remake-venv
remake-venv: ;

$(STAMP): pyproject.toml constraints.txt $(REMAKE_VENV)
	$(PYTHON) -m venv --clear $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -c constraints.txt -e '.[test]'
	touch $(STAMP)

# constraints.txt from a fresh install of pyproject.toml's ranges (the newest releases)
lock:
	rm -rf .venv-lock
	$(PYTHON) -m venv .venv-lock
	.venv-lock/bin/python -m pip install --quiet --upgrade pip
	.venv-lock/bin/python -m pip install --quiet -e '.[test]'
	{ sed -n '/^#/p' constraints.txt; .venv-lock/bin/python -m pip freeze --exclude-editable \
	  | grep -v '^aerocarry'; } > constraints.txt.new
	mv constraints.txt.new constraints.txt
	rm -rf .venv-lock

lint: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m mypy

# the real-time tests first and alone (they need the machine, before minutes of work
# on every core have slowed it), then the lockstep and unit tests on every core; each
# run fails when no test ran
test: lint
	$(PY) -m pytest -q -m "realtime and not slow"
	$(PY) -m pytest -q -n auto --dist worksteal -m "not slow and not realtime"

# the full 62 s paper scenarios (a few minutes)
test-slow: $(STAMP)
	$(PY) -m pytest -q -m slow

# the long fuzz campaign: 100,000 hostile inputs on every receiving path (minutes)
fuzz: $(STAMP)
	$(PY) -m tests.fuzz --inputs 100000

# The paper's experiment in the HIL bench (both rods; the 'I' rod again without
# consensus for Fig. 8(d)), the 'I' rod on the FMU plant and both plants' open-loop
# cross-check, the short 'I' rod in real time with every program in a process of its
# own, then the figures, the envelope and the planner dry runs.
demo: $(STAMP)
	$(VENV)/bin/hil run --scenario paper-i-rod --out $(OUT)/hil/paper-i-rod
	$(VENV)/bin/hil run --scenario paper-i-rod --no-consensus --out $(OUT)/hil/paper-i-rod-no-consensus
	$(VENV)/bin/hil run --scenario paper-l-rod --out $(OUT)/hil/paper-l-rod
	$(VENV)/bin/hil run --plant fmu --scenario paper-i-rod --out $(OUT)/hil/fmu-paper-i-rod
	$(VENV)/bin/hil crosscheck --scenario paper-i-rod-short --out $(OUT)/crosscheck/paper-i-rod
	$(VENV)/bin/hil crosscheck --scenario paper-l-rod-short --out $(OUT)/crosscheck/paper-l-rod
	$(VENV)/bin/hil run --realtime --scenario paper-i-rod-short --out $(OUT)/hil/realtime-i-rod-short
	$(VENV)/bin/groundstation plot $(OUT)/hil/paper-i-rod --compare $(OUT)/hil/paper-i-rod-no-consensus
	$(VENV)/bin/groundstation plot $(OUT)/hil/paper-l-rod
	$(VENV)/bin/groundstation plot $(OUT)/hil/fmu-paper-i-rod
	$(VENV)/bin/groundstation plot $(OUT)/hil/realtime-i-rod-short
	$(VENV)/bin/groundstation envelope --plot $(OUT)/envelope.png
	$(VENV)/bin/groundstation dryrun paper-i-rod --plot $(OUT)/dryrun-i-rod.png
	$(VENV)/bin/groundstation dryrun paper-l-rod --plot $(OUT)/dryrun-l-rod.png

bench: $(STAMP)
	$(PY) -m bench

# the lockstep bench against the number of vehicles (N = 2 to 8), in one process and
# with --workers 2: realtime factor, cost per simulated ms, peak memory, a linear fit;
# out/bench/scale.png
bench-scale: $(STAMP)
	$(PY) -m bench.scale --workers 2

# a lockstep run against `hil run --workers N` (N = 1, 2, 4, 8 up to the CPUs): the
# realtime factor and start-up, medians of interleaved rounds; .bench/workers.json
bench-workers: $(STAMP)
	$(PY) -m bench.workers --rounds 3

# instructions and simulated cache misses per 1 ms tick of paper-i-rod in lockstep,
# counted by valgrind's callgrind (repeatable where the wall clock is not; about
# 2 minutes); .bench/instructions.json
bench-instructions: $(STAMP)
	$(PY) -m bench.instructions

# a vehicle's step part by part, in the real-time daemons and in the lockstep bench
# (30 s of paper-i-rod each, about 1.5 minutes)
bench-parts: $(STAMP)
	$(PY) -m bench.daemon_parts

# a small Monte Carlo sweep on a 2-worker local Dask cluster (4 runs, a few minutes):
# out/campaign/demo/summary.md, plots/ and campaign.parquet; rerun it to resume
campaign-demo: $(STAMP)
	$(VENV)/bin/hil campaign hil/campaigns/demo.toml --workers 2 --out $(OUT)/campaign/demo

clean:
	rm -rf $(VENV) .bench $(OUT) .mypy_cache .ruff_cache .pytest_cache
