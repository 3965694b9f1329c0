# Two commands for a fresh machine with only python3: `make demo` and `make test`.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl

.PHONY: setup demo test lint bench clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	$(BIN)/mjsoft demo

test: $(STAMP)
	$(BIN)/ruff check mjsoft tests
	$(BIN)/pytest -q

bench: $(STAMP)
	$(BIN)/mjsoft bench kinematics
	$(BIN)/mjsoft bench model
	$(BIN)/mjsoft bench episode

clean:
	rm -rf $(VENV) build dist *.egg-info .pytest_cache .ruff_cache
