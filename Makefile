# The two commands of the README:
#   make run    install into .venv if needed, then run the project's main job: the comparison of
#               the SCP planner, the shipped agents and the reference policies (results/comparison/)
#   make test   install into .venv if needed, then run the test suite
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
OUT ?= results

EPISODES ?= 20
WORKERS ?= 2

.PHONY: run test install demo
install: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e '.[dev,ray]'
	touch $@

run: $(VENV)/.installed
	$(PY) scripts/compare.py --episodes $(EPISODES) --workers $(WORKERS) --out $(OUT)/comparison

demo: $(VENV)/.installed
	$(PY) scripts/demo.py --out $(OUT)/demo

test: $(VENV)/.installed
	$(PY) -m pytest -q
