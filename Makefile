PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
SHARED_TRACKS := ../shared/data/tracks

.PHONY: install test test-quick bench demo baseline clean

install:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[test]'

test:
	$(BIN)/python -m pytest -q -n 2

test-quick:
	$(BIN)/python -m pytest -q -n 2 -m "not slow"

bench:
	$(BIN)/rxr bench sim --json runs/bench_sim.json

# The built-in default job: needs nothing outside the repository (the project's own oval).
demo:
	$(BIN)/rxr eval-control --model params:datasets/params/hand_tuned.json --track oval \
		--json runs/demo/eval.json --csv runs/demo/eval.csv --plot runs/demo/plots

# The paper's baseline on the Grand Tour (needs the race-stack tracks, e.g. ../shared/data/tracks).
baseline:
	$(BIN)/rxr eval-control --model default --track grand_tour --show-prompts --json runs/baseline_grand_tour.json
	$(BIN)/rxr eval-control --model params:datasets/params/hand_tuned.json --track grand_tour --json runs/hand_tuned_grand_tour.json --plot runs/plots_grand_tour

clean:
	rm -rf runs .pytest_cache
