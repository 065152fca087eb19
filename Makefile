# One command sets everything up and runs the main job; one sets everything up and runs the tests.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin

.PHONY: setup demo test docs bench lint clean

$(BIN)/covermove: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -e ".[all,test]"
	touch $@

setup: $(BIN)/covermove

# A learner learning (D-PPO on M1 for 90 s, taught by the exact optimum: its progress bar and curve, trained afresh
# each time), then Table I: the learners' shipped runs evaluated and every solver run (results/reproduce/report.md;
# a rerun resumes it).
demo: setup
	rm -rf results/live-m1-dppo
	$(BIN)/covermove train M1 --algo dppo --teacher auto --minutes 1.5 --threads 2 --out results/live-m1-dppo
	$(BIN)/covermove curves results/live-m1-dppo -o results/live-m1-dppo.png --x wall_seconds --targets 3
	$(BIN)/covermove reproduce --quick --out results/reproduce

# The tests include tests/test_docs.py, which builds the documentation as `make docs` does.
test: setup
	$(BIN)/ruff check src tests benchmarks scripts
	$(BIN)/ruff format --check src tests benchmarks scripts
	$(BIN)/python -m pytest

# The documentation site (mkdocs.yml, docs/) into site/, warnings as errors.
docs: setup
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict

bench: setup
	$(BIN)/python benchmarks/compare_presets.py
	$(BIN)/python benchmarks/vector_env.py
	$(BIN)/python benchmarks/exact_solver.py
	$(BIN)/python benchmarks/cli_startup.py

clean:
	rm -rf $(VENV) results site
