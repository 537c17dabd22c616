# The two commands of the README: `make demo` (the main job) and `make test` (the tests).
# Both create the virtual environment and install on first use; afterwards they only
# reinstall when pyproject.toml changes (the stamp file is keyed by its hash).

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-$(shell sha1sum pyproject.toml | cut -c1-12)
export MUJOCO_GL ?= egl

.PHONY: install demo test bench clean browser

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[dev]'
	@rm -f $(VENV)/.installed-*
	@touch $@

install: $(STAMP)

demo: install
	$(BIN)/legible demo

# Debian's chromium for the browser tests (they skip, saying so, where it cannot be installed).
browser:
	@command -v chromium >/dev/null 2>&1 || { [ "$$(id -u)" = 0 ] && \
	  (apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium) \
	  || echo "chromium not installed (apt-get install chromium): browser tests will skip"; }

test: install browser
	$(BIN)/python -m pytest -q

bench: install
	$(BIN)/python benchmarks/env_step.py

clean:
	rm -rf $(VENV) benchmarks/.venv-fetch .pytest_cache
