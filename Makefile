# Two-command set-up: `make demo` and `make test` each create/refresh .venv.
# A lab with a GPU picks its own torch build, e.g.
#   make TORCH_SPEC="torch==2.13.0" PIP_TORCH_ARGS="--index-url <PyTorch CUDA wheel index>" demo
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
TORCH_SPEC ?= torch==2.13.0
PIP_TORCH_ARGS ?=
DEMO_OUT ?= demo-out

.PHONY: demo demo-quick test test-all bench venv clean docs chromium

$(VENV)/.installed: pyproject.toml Makefile requirements-mediapipe.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet $(PIP_TORCH_ARGS) "$(TORCH_SPEC)"
	$(PY) -m pip install --quiet --no-deps --require-hashes -r requirements-mediapipe.txt
	$(PY) -m pip install --quiet -e ".[test,mediapipe]"
	$(PY) -m collect.detectors.mediapipe_setup
	$(PY) tests/photos.py
	touch $@

venv: $(VENV)/.installed

demo: venv
	$(VENV)/bin/cchp demo -o $(DEMO_OUT)

demo-quick: venv
	$(VENV)/bin/cchp demo --quick -o $(DEMO_OUT)-quick

# two pytest-xdist workers (one on a one-core machine); tests/conftest.py gives each one torch/BLAS thread
TEST_WORKERS ?= -n auto --maxprocesses 2

test: venv chromium
	$(PY) -m pytest -q $(TEST_WORKERS)

test-all: venv chromium
	$(PY) -m pytest -q $(TEST_WORKERS) -m ""

# the browser tests (tests/browser.py) drive a headless Chromium: Debian's package is installed when it is
# missing and this is a root shell with apt-get; otherwise nothing is done and those tests skip, saying why
chromium:
	@if command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1; then :; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
		echo "installing Debian's chromium for the browser tests"; \
		DEBIAN_FRONTEND=noninteractive apt-get update -qq && \
		DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null || \
		echo "chromium could not be installed: the browser tests will skip"; \
	else echo "no chromium (Debian's chromium package, installed as root): the browser tests will skip"; fi

# benchmarks that need a data set (and, for some, trained models) are run by hand: see their docstrings
BENCH_ON_DATA := bench/bench_train.py bench/bench_train_vs.py bench/bench_step.py bench/bench_table1.py bench/bench_floor.py bench/bench_context.py
BENCH_SELF := $(filter-out $(BENCH_ON_DATA),$(sort $(wildcard bench/bench_*.py)))

bench: venv
	for b in $(BENCH_SELF); do echo "== $$b"; $(PY) $$b || exit 1; done
	@echo "not run (they take a data set, see each script's docstring): $(BENCH_ON_DATA)"

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache

# docs/commands.md is generated from the command tree (a test checks it is current)
docs: venv
	$(PY) -c "from cchp.cli import command_reference; print(command_reference(), end='')" > docs/commands.md
