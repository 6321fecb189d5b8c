# Two commands do all set-up on a fresh machine (each creates .venv and installs what it needs):
#   make demo   - the main job: baseline scoring on the paper contours, report and plots in results/demo
#   make test   - the test suite (unit, cross-checks, env API, doctests)
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# extra pip options of the set-up, e.g. where PyPI's torch is the CUDA build:
#   make test PIP_OPTIONS="--extra-index-url https://download.pytorch.org/whl/cpu"
PIP_OPTIONS ?=

.PHONY: demo test lint venv reproduce benchmark train clean

$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q $(PIP_OPTIONS) -c constraints.txt -e ".[rl,tune,test]"
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(PY) -m pdilc_gym.baselines.score --out results/demo

test: $(STAMP)
	$(PY) -m pytest -n 2 -q

lint: $(STAMP)
	$(PY) -m ruff check .

reproduce: $(STAMP)
	$(PY) -m pdilc_gym.baselines.reproduce --out docs

benchmark: $(STAMP)
	$(PY) -m pdilc_gym.benchmarks.run --out results/benchmark

train: $(STAMP)
	$(PY) -m pdilc_gym.agents.train --seeds 0 1 2 --tensorboard results/tb --out results/agents

clean:
	rm -rf results .pytest_cache
