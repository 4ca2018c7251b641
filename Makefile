# The two commands of the README do all the set-up: `make serve` and `make test`.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
PIP    := $(BIN)/python -m pip

.PHONY: serve test test-servers bench lint clean web

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --upgrade pip

# One stamp per set of extras; re-installs when pyproject.toml changes.
$(VENV)/.installed-run: pyproject.toml | $(BIN)/python
	$(PIP) install --quiet -e .
	touch $@

$(VENV)/.installed-test: pyproject.toml | $(BIN)/python
	$(PIP) install --quiet -e '.[test]'
	touch $@ $(VENV)/.installed-run

$(VENV)/.installed-bench: pyproject.toml | $(BIN)/python
	$(PIP) install --quiet -e '.[bench]'
	touch $@ $(VENV)/.installed-test $(VENV)/.installed-run

# The browser assets (cgahand-client.js; /viewer; /docs, /redoc) from the npm registry into
# api/static/ (not in git; see api/webassets.py). Without npm the service still runs: /docs says how.
WEB_BUILT := api/static/manifest.json
$(WEB_BUILT): web/package.json web/package-lock.json web/build.mjs $(wildcard web/src/*)
	@if command -v npm >/dev/null 2>&1; then \
		cd web && npm ci --ignore-scripts --no-audit --no-fund && npm run build; \
	else \
		echo "make: npm not found, so the web assets are not built: /docs, /redoc and" \
			"/viewer answer 503 and /static/cgahand-client.js is missing until they are." \
			"Install node 20+ with npm, then run 'make web'." >&2; \
	fi

web: $(WEB_BUILT)

serve: $(VENV)/.installed-run $(WEB_BUILT)
	$(BIN)/cgahand serve

# redis-server and PostgreSQL, which the tests start, installed when missing
test-servers:
	@scripts/test-servers.sh

test: $(VENV)/.installed-test test-servers $(WEB_BUILT)
	sh scripts/install-chromium.sh
	$(BIN)/ruff check cga service api tests bench examples
	$(BIN)/python -m pytest $(PYTEST_ARGS)

bench: $(VENV)/.installed-bench test-servers
	@for b in bench/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

lint: $(VENV)/.installed-test
	$(BIN)/ruff check cga service api tests bench examples

clean:
	rm -rf $(VENV) build *.egg-info web/node_modules api/static
