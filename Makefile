# The two commands of the README: `make demo` (the main job) and `make test` (the tests).
# Both create the virtual environment and install on first use; afterwards they only
# reinstall when pyproject.toml changes (the stamp file is keyed by its hash).

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-$(shell sha1sum pyproject.toml | cut -c1-12)


.PHONY: install demo test lint bench clean browser policies

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[dev]'
	@rm -f $(VENV)/.installed-*
	@touch $@

install: $(STAMP)

demo: install
	$(BIN)/legible demo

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

# Retrain the three bundled policies (README "Bundled policies"): all three at once, one
# per process (about 50 min on 2 cores), into policies.new/, then evaluate each and measure
# their legibility. Move policies.new/* to policies/ to bundle them. The options are
# legible/policies.py's BUNDLED_RECIPE and METHOD_RECIPE (a test holds them together).
POLICY_ARGS ?= --updates-per-iteration=60 --envs=32 --seed=1
FASTAPP_ARGS ?= --iterations=4
EFFDIST_ARGS ?= --iterations=4
TRAJDIST_ARGS ?= --iterations=5 --shield-lookahead=1.2
policies: install
	rm -rf policies.new && mkdir -p policies.new
	$(BIN)/legible train --reward fastapp $(POLICY_ARGS) $(FASTAPP_ARGS) --quiet \
	  --out policies.new/fastapp > policies.new/fastapp.log 2>&1 & \
	$(BIN)/legible train --reward effdist $(POLICY_ARGS) $(EFFDIST_ARGS) --quiet \
	  --out policies.new/effdist > policies.new/effdist.log 2>&1 & \
	$(BIN)/legible train --reward trajdist $(POLICY_ARGS) $(TRAJDIST_ARGS) --quiet \
	  --out policies.new/trajdist > policies.new/trajdist.log 2>&1 & \
	wait; tail -n 1 policies.new/*.log
	for r in fastapp effdist trajdist; do \
	  $(BIN)/legible evaluate policies.new/$$r --episodes 1000 --seed 0 --json; done
	$(BIN)/python benchmarks/legibility.py --run fastapp=policies.new/fastapp \
	  --run effdist=policies.new/effdist --run trajdist=policies.new/trajdist --episodes 0

bench: install
	$(BIN)/python benchmarks/env_step.py

clean:
	rm -rf $(VENV) benchmarks/.venv-fetch .pytest_cache
