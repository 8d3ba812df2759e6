# Two-command set-up: `make demo` and `make test` each create/refresh .venv.
# A lab with a GPU picks its own torch build, e.g.
#   make TORCH_SPEC="torch==2.13.0" PIP_TORCH_ARGS="--index-url <PyTorch CUDA wheel index>" demo
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
TORCH_SPEC ?= torch==2.13.0
PIP_TORCH_ARGS ?=
DEMO_OUT ?= demo-out

.PHONY: demo demo-quick test test-all bench venv clean

$(VENV)/.installed: pyproject.toml Makefile
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet $(PIP_TORCH_ARGS) "$(TORCH_SPEC)"
	$(PY) -m pip install --quiet -e ".[test]"
	touch $@

venv: $(VENV)/.installed

demo: venv
	$(VENV)/bin/cchp demo --out $(DEMO_OUT)

demo-quick: venv
	$(VENV)/bin/cchp demo --quick --out $(DEMO_OUT)-quick

test: venv
	$(PY) -m pytest -q

test-all: venv
	$(PY) -m pytest -q -m ""

bench: venv
	for b in bench/bench_*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
