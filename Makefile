# The two commands of the README: `make demo` and `make test`. Both create or update .venv.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
DEMO_OUT ?= demo-output

.PHONY: demo test bench lint typecheck clean install browser browser-deps docs figures

install: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	@test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --disable-pip-version-check -c constraints.txt -e '.[dev]'
	@touch $(STAMP)

# The main job on built-in defaults: train a cyber player by the default method (imitation
# of VT4's control law, closed loop), validate it, assess its equivalence to VT4 beside the
# shipped CP's, write the report (--quick: 20 validation trials and 4 assessment blocks;
# drop it for the full run: 60 trials and 20 blocks).
demo: $(STAMP)
	$(BIN)/cyberplayer reproduce --quick --out $(DEMO_OUT) --force

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks examples
	$(BIN)/ruff format --check src tests benchmarks examples
	$(BIN)/lint-imports

typecheck: $(STAMP)
	$(BIN)/mypy

# The browser test drives Debian's chromium with Playwright (no browser download). As root
# with apt-get (CI), install it when missing; elsewhere that test skips itself.
browser:
	@if [ ! -x /usr/bin/chromium ] && [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
		echo "installing Debian's chromium for the browser test"; \
		(apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null) \
			|| echo "chromium could not be installed: the browser test will be skipped"; \
	fi

# ONNX Runtime Web for examples/browser (docs/browser.md), at the version package-lock.json
# pins; without npm the page's test skips itself.
BROWSER_DIR := examples/browser
BROWSER_STAMP := $(BROWSER_DIR)/node_modules/.installed-stamp

browser-deps: $(BROWSER_STAMP)

$(BROWSER_STAMP): $(BROWSER_DIR)/package.json $(BROWSER_DIR)/package-lock.json
	@if command -v npm >/dev/null; then \
		cd $(BROWSER_DIR) && npm ci --ignore-scripts --no-audit --no-fund --loglevel=error \
			&& touch node_modules/.installed-stamp; \
	else echo "npm not found: the browser page's test will be skipped"; fi

# Two test processes (pytest-xdist): the suite's long tests wait on servers, Ray and
# subprocesses, so two share two cores well. TEST_WORKERS=0 runs it in one process.
TEST_WORKERS ?= 2

test: $(STAMP) lint typecheck browser browser-deps
	$(BIN)/python -m pytest -n $(TEST_WORKERS) src tests

# The command reference, generated from the parsers and docs/cli-notes/ (a test fails when
# the committed docs/cli.md differs from it).
docs: $(STAMP)
	$(BIN)/python -m cyberplayer.app.reference --out docs/cli.md

# The benchmarks' baselines (Stable-Baselines3, ONNX Runtime) are in the dev extra.
bench: $(STAMP)
	$(BIN)/python benchmarks/run.py

# Every figure of docs/method.md (PNG, docs/figures/): a trial, an oracle sweep and the gate
# rate of VT4's own law recomputed (2-3 CPU minutes), the rest replotted from docs/lab/data.
figures: $(STAMP)
	$(BIN)/python examples/method_figures.py --out docs/figures

clean:
	rm -rf $(VENV) $(DEMO_OUT) .pytest_cache .mypy_cache .ruff_cache $(BROWSER_DIR)/node_modules
