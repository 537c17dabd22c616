# The two commands of the README: `make demo` (the main job) and `make test` (the tests).
# Both create the virtual environment and install on first use; afterwards they only
# reinstall when pyproject.toml changes (the stamp file is keyed by its hash).

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-$(shell sha1sum pyproject.toml | cut -c1-12)


.PHONY: install demo test lint docs bench clean browser policies figures

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[dev]'
	@rm -f $(VENV)/.installed-*
	@touch $@

# Also points git at .githooks/ (the commit-message check) in a git checkout.
install: $(STAMP)
	@git rev-parse --git-dir >/dev/null 2>&1 && git config core.hooksPath .githooks || true

# `make demo PORT=8080` serves it on another port.
PORT ?= 8000
demo: install
	$(BIN)/legible demo --port $(PORT)

# Debian's chromium for the browser tests (they skip, saying so, where it cannot be installed;
# with CI set, a missing chromium fails the run instead).
browser:
	@command -v chromium >/dev/null 2>&1 || { [ "$$(id -u)" = 0 ] && \
	  (apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium) \
	  || echo "chromium not installed (apt-get install chromium): browser tests will skip"; }

# One pytest-xdist worker per core (the tests of one rendered clip set share a worker); the
# 15 slowest tests are listed at the end, to see where the suite's time goes, and every
# skipped test with its reason (-rs).
test: install browser
	$(BIN)/python -m pytest -q -rs -n auto --dist loadgroup --durations=15

# ruff (style, imports, common bugs) over the tree and mypy over every package.
lint: install
	$(BIN)/ruff check .
	$(BIN)/mypy

# Retrain the bundled policies (docs/methods.md, "Across training seeds"): `legible sweep`
# trains every default method by its recipe (contracts/methods.py, legible/policies.py),
# 5 seeds each, on Ray into sweeps/bundled/ (resumable: rerun after a stop), evaluates and
# measures every run, then copies each method's median seed to policies.new/. Move
# policies.new/* to policies/ to bundle them.
policies: install
	$(BIN)/legible sweep --out sweeps/bundled --bundle policies.new

# The marked tables and figures of the README and docs/*.md from the files that hold them.
figures: install
	$(BIN)/python tools/docs_figures.py

# The docs site into site/ (mkdocs-material; a broken link or a missing page fails it).
docs: install
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --quiet

bench: install
	$(BIN)/python benchmarks/env_step.py

clean:
	rm -rf $(VENV) benchmarks/.venv-fetch .pytest_cache site
