# Two commands do all set-up on a fresh machine with only python3:
#   make train   # virtualenv + package, then the main job on the bundled default config
#   make test    # the same virtualenv + the dev extra, then the whole test suite
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
PIP    := $(VENV)/bin/pip -q --disable-pip-version-check
WORKDIR ?= runs/default
CONFIG  ?= experiments/configs/default.py

.PHONY: train test lint evaluate evaluate-pretrained benchmark clean

$(VENV)/.base: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PIP) install -U pip
	$(PIP) install -e .
	touch $@

$(VENV)/.dev: $(VENV)/.base
	$(PIP) install -e '.[dev]'
	touch $@

train: $(VENV)/.base
	$(PY) -m experiments.train --config $(CONFIG) --workdir $(WORKDIR)

evaluate: $(VENV)/.base
	$(PY) -m experiments.evaluate --workdir $(WORKDIR)

# The shipped policy (make train's run, exported): its tables without training.
evaluate-pretrained: $(VENV)/.base
	$(PY) -m experiments.evaluate --workdir experiments/pretrained/default

test: $(VENV)/.dev
	$(PY) -m pytest -n 2 --dist loadgroup --durations=15 $(PYTEST_ARGS) tests

lint: $(VENV)/.dev
	$(VENV)/bin/ruff check . && $(VENV)/bin/ruff format --check .

benchmark: $(VENV)/.base
	$(PY) -m experiments.benchmark all

clean:
	rm -rf $(VENV) runs
