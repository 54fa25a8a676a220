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

.PHONY: install demo test test-quick lint experience fuzz
install: $(STAMP)

# The main job on its embedded default: the emulated world and three robots' daemons as
# separate processes on loopback zenoh; they elect a leader, which plans a push of all
# three side by side, and push the box that blocks them together.
demo: $(STAMP)
	$(BIN)/onboard demo

# The whole suite on every core (pytest-xdist); CI runs this.
test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q -n auto

# For development: the suite without the tests marked slow (pyproject.toml's markers).
test-quick: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q -n auto -m "not slow"

# The input fuzzing of tests/test_fuzz_inputs.py at length: FUZZ_EXAMPLES mutants of every
# file kind through the real commands (CI runs 20 per kind), then per kind what was run,
# accepted, refused, and broke (tracebacks, changed inputs: 0 expected). Reports and the
# shortest failing input of each finding go to out/fuzz/.
FUZZ_EXAMPLES ?= 10000
fuzz: $(STAMP)
	rm -rf out/fuzz
	ONBOARD_FUZZ_EXAMPLES=$(FUZZ_EXAMPLES) ONBOARD_FUZZ_REPORT=out/fuzz \
		$(BIN)/python -m pytest -q -n auto -p no:cacheprovider tests/test_fuzz_inputs.py; \
		status=$$?; $(BIN)/python tests/test_fuzz_inputs.py out/fuzz; exit $$status

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

# The seed experience memory: every suite scenario solved by TTS for 10 s, offered in
# suite order (wall-clock budgets, so a rebuild may differ in its statistics).
experience: $(STAMP)
	rm -f models/experience.json.new
	for name in $$($(BIN)/python -c "from sim_hw.scenarios import scenario_names; print(*scenario_names())"); do \
		$(BIN)/onboard plan --scenario $$name --algo tts --budget-s 10 --remember models/experience.json.new || exit 1; \
	done
	mv models/experience.json.new models/experience.json

