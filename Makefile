# Two commands for a fresh clone: `make demo` and `make test`.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# test processes (pytest-xdist); each test file stays in one of them (its module fixtures with it),
# the longest files first (tests/conftest.py, LONGEST_FILES), so the processes finish together
TEST_WORKERS ?= 2

.PHONY: demo test install lint bench clean api

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV) || python3 -m venv $(VENV)
	$(PY) -m pip install --upgrade pip >/dev/null
	$(PY) -m pip install -e ".[dev]"
	$(PY) -c "import torchrl._torchrl" || (echo "torchrl's compiled extension does not load: torch and torchrl versions do not match" && exit 1)
	@touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	OMP_NUM_THREADS=1 $(VENV)/bin/bearingrl demo --out results/demo

test: $(STAMP)
	OMP_NUM_THREADS=1 $(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile --no-loadscope-reorder tests

lint: $(STAMP)
	$(VENV)/bin/ruff check bearingrl tests experiments examples tools

api: $(STAMP)
	$(PY) tools/api_reference.py --out docs/api

bench: $(STAMP)
	OMP_NUM_THREADS=1 $(VENV)/bin/bearingrl bench env

clean:
	rm -rf $(VENV) results runs .pytest_cache
