# Two commands for a fresh machine with only python3: `make demo` and `make test`.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl

.PHONY: setup demo test lint bench clean docs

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

# The API reference from the docstrings: every public top-level module and subpackage of mjsoft (the package's
# __all__ names its functions, not its modules, so they are listed). Open docs/api/index.html.
API_MODULES := import pkgutil, mjsoft; print('mjsoft', *sorted('mjsoft.' + m.name for m in pkgutil.iter_modules(mjsoft.__path__) if not m.name.startswith('_')))

docs: $(STAMP)
	$(BIN)/pip install --quiet -e '.[docs,gym]'
	rm -rf docs/api
	$(BIN)/pdoc --docformat google --output-directory docs/api $$($(BIN)/python -c "$(API_MODULES)")
	@echo "API reference: docs/api/index.html"

clean:
	rm -rf $(VENV) build dist *.egg-info .pytest_cache .ruff_cache
