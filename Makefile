# Two entry points for users: `make demo` and `make test`. Both create (or reuse) .venv with
# exactly the versions recorded in uv.lock (with hashes): `make demo` the runtime only, `make test`
# adds the test extra, `make docs` the docs extra, `make notebook` the notebook extra (JupyterLab).
# `make test` = lint (ruff, mypy on pipeline/) + pytest.
# Maintainers: `make lock` refreshes uv.lock after editing pyproject.toml; `make test-latest` and
# `make test-oldest` run the suite against the newest and the lowest versions pyproject allows.
PYTHON     ?= python3
VENV       := .venv
BIN        := $(VENV)/bin
# One stamp per selection of uv.lock installed into .venv: the runtime, and each extra on top.
STAMP      := $(VENV)/.synced-runtime
STAMP_TEST := $(VENV)/.synced-test
STAMP_DOCS := $(VENV)/.synced-docs
STAMP_NOTEBOOK := $(VENV)/.synced-notebook
UV_VERSION := 0.13.15
# uv from PATH when there is one, else a private copy bootstrapped with pip into .uv/ (uv is an
# ordinary PyPI package, so nothing but Python is needed).
UV         ?= $(shell command -v uv 2>/dev/null || echo .uv/bin/uv)
# uv must use the Python the user named, never download one of its own.
export UV_PYTHON_DOWNLOADS := never

# Prints a line every 10 s while the command in $(1) runs, so an install is never silent, even
# without a terminal (uv draws progress bars only on one).
# (sleep's own output goes nowhere, so a pipe reading make's output closes when the command ends;
# the trap stops the heartbeat whichever way the command ends.)
define with_heartbeat
	@( i=0; while sleep 10 </dev/null >/dev/null 2>&1; do i=$$((i+10)); \
	   echo "  ... still installing ($${i} s)"; done ) & \
	beat=$$!; trap 'kill $$beat 2>/dev/null' EXIT; $(1)
endef

.PHONY: demo next-steps notebook paper test test-fast test-fast-coverage lint lock check-lock \
        test-latest test-oldest bench docs clean

.uv/bin/uv:
	@echo "uv not on PATH: installing uv $(UV_VERSION) into .uv/ with pip"
	$(PYTHON) -m venv .uv
	.uv/bin/python -m pip install --quiet --disable-pip-version-check "uv==$(UV_VERSION)"

# One clear line, and a failure, when pyproject.toml was edited without refreshing the lock.
check-lock: | $(UV)
	@$(UV) lock --check --quiet --python $(PYTHON) 2>/dev/null || { \
	  echo "make: uv.lock is out of date with pyproject.toml: run 'make lock' and commit uv.lock" >&2; \
	  exit 1; }

# `uv sync --frozen --inexact [--extra X]`: the runtime dependencies plus extra X exactly as
# locked, never removing what another selection installed (so `make demo` after `make test`
# keeps the test tools, and none reinstalls while its stamp is newer than the lock).
define sync_selection
	@$(MAKE) --no-print-directory check-lock
	@echo "installing the locked environment (uv.lock, $(if $(1),extra $(1),runtime only)) into $(VENV)..."
	$(call with_heartbeat,$(UV) sync --frozen --inexact $(if $(1),--extra $(1) )--python $(PYTHON))
	@touch $@
	@echo "installed into $(VENV); later runs reuse it"
endef

$(STAMP): uv.lock pyproject.toml | $(UV)
	$(call sync_selection,)

$(STAMP_TEST): uv.lock pyproject.toml | $(UV)
	$(call sync_selection,test)

$(STAMP_DOCS): uv.lock pyproject.toml | $(UV)
	$(call sync_selection,docs)

$(STAMP_NOTEBOOK): uv.lock pyproject.toml | $(UV)
	$(call sync_selection,notebook)

lock: | $(UV)
	$(UV) lock --python $(PYTHON)

# The run always goes (it resumes, or checks a complete run's stored bytes and computes nothing);
# the report is redrawn only when the run changed the store (a run that computes or repairs
# anything rewrites the store's root zarr.json, the resume of a complete intact run writes
# nothing) or the code or environment that draws it changed (docs/integrity-checks.md).
demo: $(STAMP)
	$(BIN)/cascade run sweeps/quickstart.toml --store results
	@$(MAKE) --no-print-directory results/quickstart.html
	@$(MAKE) --no-print-directory next-steps

# The demo's last lines: what to do next, each a command that works as printed from the
# project root (tests/packaging/test_next_steps.py runs them).
next-steps:
	@echo ""
	@echo "next steps (from this directory; or 'source $(BIN)/activate' first, then plain 'cascade ...'):"
	@echo "  $(BIN)/python -m webbrowser results/quickstart.html  # open the report"
	@echo "  $(BIN)/cascade explore quickstart                    # every peak, interactive (docs/explore.md)"
	@echo "  make paper                                              # HC20 reproduced, figure by figure (docs/paper.md)"

# The tutorial notebook (examples/tour.ipynb) in JupyterLab: the notebook extra. (Jupyter refuses
# to run as root without --allow-root: given only then, e.g. in a container.)
notebook: $(STAMP_NOTEBOOK)
	$(BIN)/jupyter lab $(if $(filter 0,$(shell id -u)),--allow-root )examples/tour.ipynb

# (and when `cascade explore` has written the run's explorer since: the report links it)
results/quickstart.html: results/quickstart.zarr/zarr.json $(STAMP) $(shell find pipeline -name '*.py') \
                         $(wildcard results/quickstart-explore.html)
	$(BIN)/cascade report results/quickstart.zarr -o $@

# HC20 reproduced (docs/paper.md): the paper sweeps run, or reused from ./catalog, then
# paper/paper.html with every figure (PNG and PDF beside it) and every claim checked.
paper: $(STAMP)
	$(BIN)/cascade paper --out paper --store results

lint: $(STAMP_TEST) check-lock
	$(BIN)/ruff check pipeline tests benchmarks
	$(BIN)/mypy

# With N > 0 workers the tests run in N processes (pytest-xdist), one test file at a time each
# (a file's fixtures are built once) and every SLURM test in one of them (tests/tiers.py
# xdist_group). make test (CI) runs serially by default: its heavy tests already use both cores
# of a 2-core machine (tests/README.md); the fast tier, in-process, runs in 2 workers.
TEST_WORKERS ?= 0
FAST_WORKERS ?= 2
parallel = $(if $(filter 0,$(1)),,-n $(1) --dist loadgroup)

test: $(STAMP_TEST) check-lock lint
	$(BIN)/python -m pytest -q $(call parallel,$(TEST_WORKERS))

# The fast tier (tests/README.md): every test without a heavy marker (no Dask worker processes,
# subprocesses, browser, SLURM, golden full runs or slow tests), after ruff (seconds; mypy is
# left to make lint and make test). FAST_TIER must equal tests/tiers.py FAST (a test checks).
FAST_TIER := not (cluster or process or browser or slurm or golden or slow)
test-fast: $(STAMP_TEST) check-lock
	$(BIN)/ruff check pipeline tests benchmarks
	$(BIN)/python -m pytest -q $(call parallel,$(FAST_WORKERS)) -m "$(FAST_TIER)"

# The fast tier under coverage: which modules of pipeline/ it reaches (the report lists every
# module, 0% for one it never imports; build/coverage-fast/index.html line by line).
test-fast-coverage: $(STAMP_TEST)
	mkdir -p build
	$(BIN)/python -m coverage run -m pytest -q -m "$(FAST_TIER)"
	$(BIN)/python -m coverage report --skip-covered --sort=cover
	$(BIN)/python -m coverage html -q -d build/coverage-fast

# Drift seen before users see it: a throw-away environment resolved afresh (not from uv.lock),
# with the newest versions pyproject.toml allows, or with the lowest versions of the direct
# dependencies (transitive ones newest), and the whole suite in it.
define test_resolution
	rm -rf $(1)
	$(UV) venv --quiet --python $(PYTHON) $(1)
	$(call with_heartbeat,$(UV) pip install --python $(1)/bin/python --resolution $(2) -e '.[test,docs]')
	$(UV) pip freeze --python $(1)/bin/python > $(1)/versions.txt
	@echo "versions installed: $(1)/versions.txt"
endef

# The newest releases: lint too, since a new ruff, mypy or library stub is drift as well.
test-latest: | $(UV)
	$(call test_resolution,.venv-latest,highest)
	.venv-latest/bin/ruff check pipeline tests benchmarks
	.venv-latest/bin/mypy
	.venv-latest/bin/python -m pytest -q

# The lowest releases: the tests only. Type-checking against the oldest numpy and matplotlib
# stubs says nothing about whether the code runs there; the locked mypy is the project's check.
test-oldest: | $(UV)
	$(call test_resolution,.venv-oldest,lowest-direct)
	.venv-oldest/bin/python -m pytest -q

# The documentation site (docs/conf.py): Sphinx with MyST Markdown, built from scratch with every
# warning an error and nitpicky cross-references, so a link to a page, anchor or image that does
# not exist fails the build; then the test of section references by name (README "X") and
# tests/docs/test_site.py on the site just built (links, sidebars, the header at 1280 px).
docs: $(STAMP_TEST) $(STAMP_DOCS)
	rm -rf build/docs
	$(BIN)/sphinx-build -E -W --keep-going -n -q -c docs -b html . build/docs
	DOCS_SITE=build/docs $(BIN)/python -m pytest -q tests/docs/test_docs_links.py \
	  tests/docs/test_repo_self_contained.py tests/docs/test_site.py
	@echo "documentation: build/docs/docs/index.html"

bench: $(STAMP)
	$(BIN)/python benchmarks/imf_eval.py
	$(BIN)/python benchmarks/cascade_mc.py
	$(BIN)/python benchmarks/cascade_exact.py

clean:
	rm -rf $(VENV) .venv-latest .venv-oldest .uv build *.egg-info .pytest_cache .ruff_cache
