# Everything a user or CI runs goes through these targets.
# `make demo` and `make test` set up the virtual environment on first use.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
PYTEST_ARGS ?=
# The PyTorch installed before the package. On these machines pip finds torch 2.13.0 as a local CPU
# wheel; elsewhere pick the CPU build explicitly, e.g.
#   make install TORCH=torch TORCH_PIP_ARGS="--index-url https://download.pytorch.org/whl/cpu"
TORCH ?= torch==2.13.0
TORCH_PIP_ARGS ?=

.PHONY: install demo test test-slow lint format bench clean

$(STAMP): setup.cfg pyproject.toml
	python3 -m venv $(VENV)
	# PyTorch first, so that pip does not pull a multi-GB CUDA build as the package's dependency.
	$(PY) -m pip install --quiet $(TORCH_PIP_ARGS) "$(TORCH)"
	$(PY) -m pip install --quiet -e ".[tests,zoo,pomdp]"
	touch $(STAMP)

install: $(STAMP)

demo: install
	$(PY) -m sb3_aerr.demo --out runs/demo

test: install
	$(PY) -m pytest -m "not slow" $(PYTEST_ARGS)

test-slow: install
	$(PY) -m pytest -m slow $(PYTEST_ARGS)

lint: install
	$(PY) -m ruff check sb3_aerr envs tests
	$(PY) -m mypy sb3_aerr envs

format: install
	$(PY) -m ruff check --fix sb3_aerr envs tests
	$(PY) -m ruff format sb3_aerr envs tests

bench: install
	$(PY) -m sb3_aerr.bench all

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .mypy_cache .ruff_cache
