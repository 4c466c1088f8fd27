# Two entry points for users: `make demo` and `make test`. Both create (or reuse) .venv.
# `make test` = lint (ruff, mypy on pipeline/) + pytest.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test lint bench clean

# Installing is not silent: pip prints what it downloads and installs (with progress bars on a
# terminal), so a first `make demo` or `make test` shows why it takes a while.
$(STAMP): pyproject.toml
	@echo "installing dependencies into $(VENV) (first time only, about 1-2 min)..."
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --progress-bar on --upgrade pip
	$(BIN)/python -m pip install --progress-bar on -e '.[test]'
	touch $(STAMP)
	@echo "installed into $(VENV); later runs reuse it (delete it or edit pyproject.toml to reinstall)"

demo: $(STAMP)
	$(BIN)/cascade run sweeps/quickstart.toml --store results
	$(BIN)/cascade report results/quickstart.zarr -o results/quickstart.html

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
