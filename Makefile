# The README's two commands: `make demo` and `make test`. Both are idempotent on a fresh machine.
# `make check` is the edit-test loop: every test but those marked slow (docs/architecture.md).
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.trailnav-installed

export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl
export OMP_NUM_THREADS ?= 2
# Idle OpenMP threads sleep instead of spinning, so that they leave the cores to the other threads and processes
# (the renderer, parallel tests) on a machine with few cores.
export OMP_WAIT_POLICY ?= PASSIVE

.PHONY: install demo test check clean

$(PY):
	python3 -m venv $(VENV)
	$(PY) -m pip install -q -U pip

$(STAMP): $(PY) pyproject.toml
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/trailnav demo

# Each test folder runs in its own pytest process, and in the folders that fly, train and render most each test
# file does: native state one leaves behind (GL contexts, inference runtimes' thread pools) cannot reach another,
# and a native crash takes down one file's tests, not the rest. Every group runs even when one fails; the exit
# status says if any did.
TEST_GROUPS := tests/control $(sort $(wildcard tests/deploy/test_*.py)) $(sort $(wildcard tests/flight/test_*.py)) \
	$(sort $(wildcard tests/learn/test_*.py)) tests/nets tests/perception tests/sim tests/vehicles "tests/test_*.py"

test: $(STAMP)
	@status=0; failed=""; for group in $(TEST_GROUPS); do echo "== $$group"; \
	$(PY) -m pytest -q $$group || { status=1; failed="$$failed $$group"; }; done; \
	if [ $$status -ne 0 ]; then echo "failed:$$failed"; fi; exit $$status

check: $(STAMP)
	$(PY) -m pytest -q -m "not slow"

clean:
	rm -rf $(VENV) runs .pytest_cache
