# The README's two commands: `make demo` and `make test`. Both are idempotent on a fresh machine.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.trailnav-installed

export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl
# Keep telemetry ids and caches out of the user's home during tests.
export OMP_NUM_THREADS ?= 2

.PHONY: install demo test clean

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

test: $(STAMP)
	$(PY) -m pytest -q

clean:
	rm -rf $(VENV) runs .pytest_cache
