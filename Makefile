# Quick start: `make demo` and `make test`. Both create .venv first if it is missing.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup test lint demo clean

setup: $(STAMP)

$(STAMP): requirements.txt setup.py
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip==26.3
	$(BIN)/pip install --quiet -r requirements.txt
	$(BIN)/pip install --quiet --no-deps --no-build-isolation -e .
	touch $(STAMP)

lint: $(STAMP)
	$(BIN)/ruff check .

test: lint
	$(BIN)/python -m pytest

# The node live on the bundled test bags: error table and where the time went on stdout, out/demo.png,
# recorded bags in out/. demo.py gets the start (epoch seconds) and the time make setup took (creating
# .venv, or checking it is up to date) in PROMP_DEMO_STARTED and PROMP_DEMO_SETUP_SECONDS.
demo:
	@start=$$(date +%s.%N); $(MAKE) --no-print-directory setup && \
	PROMP_DEMO_STARTED=$$start PROMP_DEMO_SETUP_SECONDS=$$(awk "BEGIN {print $$(date +%s.%N) - $$start}") \
	$(BIN)/python scripts/demo.py

clean:
	rm -rf $(VENV) build install log out
