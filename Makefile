# keytween: `make demo` sets everything up and runs the main job; `make test` runs the whole suite (what CI
# runs); `make test-fast` the unit tier (every test not marked slow, under a minute).
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
PIP := $(PY) -m pip --disable-pip-version-check -q
# The CPU build of torch that lies on this machine's disk; a GPU user may install any torch >= 2.2 first.
TORCH ?= torch==2.13.0

.PHONY: demo test test-fast mutation-check lint format clean

$(VENV)/.created:
	$(PYTHON) -m venv $(VENV)
	$(PY) -c "import torch" 2>/dev/null || $(PIP) install "$(TORCH)"
	touch $@

# The demo writes MP4 previews: the video extra. The tests need every extra (dev includes all).
$(VENV)/.installed: $(VENV)/.created pyproject.toml
	$(PIP) install -e ".[video]"
	touch $@

$(VENV)/.dev-installed: $(VENV)/.installed
	$(PIP) install -e ".[dev]"
	touch $@

demo: $(VENV)/.installed
	$(VENV)/bin/keytween demo --out out/demo

test: $(VENV)/.dev-installed
	$(PY) -m pytest -q

test-fast: $(VENV)/.dev-installed
	$(PY) -m pytest -q -m "not slow"

# Whether the tests catch each break of the keyframe guarantee (benchmarks/mutation_check.py; minutes).
mutation-check: $(VENV)/.dev-installed
	$(PY) benchmarks/mutation_check.py

lint: $(VENV)/.dev-installed
	$(PY) -m ruff check src tests benchmarks tools
	$(PY) -m ruff format --check src tests benchmarks tools

format: $(VENV)/.dev-installed
	$(PY) -m ruff format src tests benchmarks tools
	$(PY) -m ruff check --fix src tests benchmarks tools

clean:
	rm -rf $(VENV) out
