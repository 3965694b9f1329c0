# Two commands for a fresh machine with only python3: `make demo` and `make test`.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl

.PHONY: setup demo test lint bench media docs clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	$(BIN)/mjsoft demo

test: $(STAMP)
	$(BIN)/ruff check mjsoft tests examples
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

# The README's GIF and still (renders/preview/) from a fresh run of scene (a), so they cannot go stale.
MEDIA_RUN := renders/.media-run
media: $(STAMP)
	rm -rf $(MEDIA_RUN)
	$(BIN)/mjsoft compare plane --seeds 1 --out $(MEDIA_RUN) --video renders/preview/plane_mfi_vs_apf.gif \
		--size 240x180 --fps 5
	$(BIN)/mjsoft render $(MEDIA_RUN)/compare-*/plane-mfi-* --still renders/preview/plane_mfi.png --size 480x360 --quiet
	rm -rf $(MEDIA_RUN)

clean:
	rm -rf $(VENV) build dist *.egg-info .pytest_cache .ruff_cache
