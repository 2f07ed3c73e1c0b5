PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
TEST_STAMP := $(VENV)/.installed-test

.PHONY: run test bench clean lock

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip

LOCK := requirements-lock.txt

# the lock holds the versions the suite was last run with; `make lock` writes it anew from the environment
$(STAMP): pyproject.toml $(LOCK) | $(BIN)/python
	$(BIN)/pip install --quiet -c $(LOCK) -e .
	touch $@

$(TEST_STAMP): pyproject.toml $(LOCK) | $(BIN)/python
	$(BIN)/pip install --quiet -c $(LOCK) -e '.[test]'
	touch $@ $(STAMP)

run: $(STAMP)
	$(BIN)/closedchain reproduce paper --out results/paper --overwrite

# loadgroup: tests marked with one xdist_group run on one worker, so the loops they share compile once
test: $(TEST_STAMP)
	$(BIN)/python -m pytest -q -n auto --dist loadgroup

clean:
	rm -rf $(VENV) results .pytest_cache

bench: $(TEST_STAMP)
	$(BIN)/python benchmarks/run.py

lock: $(TEST_STAMP)
	$(BIN)/pip freeze --exclude-editable | grep -v '^closedchain' > $(LOCK)
