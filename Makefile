# Two entry points for users: `make demo` and `make test`. Both create (or reuse) .venv.
# `make test` = lint (ruff, mypy on pipeline/) + pytest.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test lint bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/cascade run sweeps/quickstart.toml --store results

lint: $(STAMP)
	$(BIN)/ruff check pipeline tests benchmarks
	$(BIN)/mypy

test: $(STAMP) lint
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/python benchmarks/imf_eval.py
	$(BIN)/python benchmarks/cascade_mc.py
	$(BIN)/python benchmarks/cascade_exact.py

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .ruff_cache
