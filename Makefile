# Two commands set everything up on a fresh machine:
#   make demo   # the main job on the built-in simulator
#   make test   # the test suite
# Each creates the virtual environment it needs (.venv) from pyproject.toml.

PYTHON ?= python3
VENV   ?= .venv
PY      = $(VENV)/bin/python
STAMP   = $(VENV)/.installed
JS_STAMP = tests/js/node_modules/.installed

.PHONY: venv test demo paper bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -e '.[test]'
	touch $(STAMP)

# The MCAP readers Foxglove uses, for tests/test_foxglove.py (skipped without npm).
$(JS_STAMP): tests/js/package.json tests/js/package-lock.json
	@if command -v npm >/dev/null; then \
	  npm ci --prefix tests/js --no-audit --no-fund && touch $(JS_STAMP); fi

venv: $(STAMP)

test: $(STAMP) $(JS_STAMP)
	$(PY) -m pytest -q

demo: $(STAMP)
	$(VENV)/bin/turretd demo

paper: $(STAMP)
	$(VENV)/bin/turretd paper

bench: $(STAMP)
	@command -v cyclictest >/dev/null || apt-get install -y -q rt-tests >/dev/null || \
	  echo "cyclictest (Debian rt-tests) not installed: the loop benchmark runs without its baseline"
	$(PY) -m bench

clean:
	rm -rf $(VENV) out .pytest_cache
