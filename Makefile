# The two commands of README's quick start: `make demo` and `make test`.
# Each creates .venv with Python 3.11 (or $PYTHON) and installs what it needs into it.
PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

.PHONY: install demo test lint
install: $(STAMP)

# The main job on its embedded default.
demo: $(STAMP)
	$(BIN)/sim-hw dataset --set primitive --objects 4 --workers 2 --png --out out/dataset-demo
	@echo "dataset in out/dataset-demo: manifest.json, objects/*/trajectories.png"

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
