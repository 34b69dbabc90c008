# Set-up and the two jobs: `make bench` (the default benchmark) and `make test`.
# The venv is made on first use; the CPU wheel of torch goes in first so that nothing
# pulls a CUDA build. Elsewhere: make TORCH="torch --index-url https://download.pytorch.org/whl/cpu"
PYTHON ?= python3
VENV ?= .venv
TORCH ?= torch==2.13.0
BIN := $(VENV)/bin

.PHONY: bench test lint docs clean

bench: $(VENV)/.installed
	$(BIN)/fdd-bench run --env fdd_envs/SeriesPlant-v0 --agent cusum --seeds 5 --out results/seriesplant-cusum

test: $(VENV)/.installed
	$(BIN)/python -m pytest

lint: $(VENV)/.installed
	$(BIN)/ruff check fdd_envs agents benchmarks tests mkdocs_hooks.py
	$(BIN)/ruff format --check fdd_envs agents benchmarks tests mkdocs_hooks.py

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet $(TORCH)
	$(BIN)/pip install --quiet -e ".[dev]"
	touch $@

clean:
	rm -rf $(VENV) results .pytest_cache

docs: $(VENV)/.installed
	$(BIN)/mkdocs build --strict --site-dir site
