# Two commands on a fresh machine: `make demo` and `make test`. Each makes the
# virtual environment .venv and installs the project with what it needs.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
OUT ?= out

.PHONY: test lint demo bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

lint: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m mypy

test: lint
	$(PY) -m pytest -q

demo: $(STAMP)
	$(VENV)/bin/groundstation envelope --plot $(OUT)/envelope.png
	$(VENV)/bin/groundstation dryrun paper-i-rod --plot $(OUT)/dryrun-i-rod.png
	$(VENV)/bin/groundstation dryrun paper-l-rod --plot $(OUT)/dryrun-l-rod.png

bench: $(STAMP)
	$(PY) -m bench

clean:
	rm -rf $(VENV) .bench $(OUT) .mypy_cache .ruff_cache .pytest_cache
