# The two commands of the README:
#   make run    install into .venv if needed, then run the project's main job: the comparison of
#               the SCP planner, the shipped agents and the reference policies (results/comparison/)
#   make test   install into .venv (and Debian's chromium, for the report page's test) if needed,
#               then run the test suite
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
OUT ?= results

EPISODES ?= 20
WORKERS ?= 2
# The browser that tests/test_report_html.py renders report.html in: Debian's chromium package.
CHROMIUM := /usr/bin/chromium
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)

.PHONY: run test install demo results-table
install: $(VENV)/.installed

$(CHROMIUM):
	$(SUDO) apt-get update
	$(SUDO) env DEBIAN_FRONTEND=noninteractive apt-get install -y chromium

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e '.[dev,ray]'
	touch $@

run: $(VENV)/.installed
	$(PY) scripts/compare.py --episodes $(EPISODES) --workers $(WORKERS) --out $(OUT)/comparison

# The README's results table from the comparison's JSON (after make run).
results-table: $(VENV)/.installed
	$(PY) scripts/results_table.py --json $(OUT)/comparison/comparison.json --out README.md

demo: $(VENV)/.installed
	$(PY) scripts/demo.py --out $(OUT)/demo

test: $(VENV)/.installed $(CHROMIUM)
	$(PY) -m pytest -q
