PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
SHARED_TRACKS := ../shared/data/tracks

.PHONY: install lint test test-quick bench bench-llm demo demo-llm baseline tiny data oracle clean

install:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[test]'

lint:
	$(BIN)/ruff check robotxr1_cli tests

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

# The project's own tiny model (HF folder) and its GGUF conversions: every LLM code path runs on it offline.
tiny: models/tiny-q5_k_m.gguf
models/tiny/config.json:
	$(BIN)/rxr init-tiny --out models/tiny --force
models/tiny-f16.gguf: models/tiny/config.json
	$(BIN)/rxr quantize --model models/tiny --type f16 --out $@ --force
models/tiny-q5_k_m.gguf: models/tiny-f16.gguf
	$(BIN)/rxr quantize --model models/tiny --type q5_k_m --out $@ --force

# A language model in the loop, offline: the (untrained) tiny model, grammar-constrained, on the oval.
demo-llm: tiny
	$(BIN)/rxr eval-control --model models/tiny-q5_k_m.gguf --track oval --json runs/demo/llm_eval.json

bench-llm: tiny
	$(BIN)/rxr bench inference --model models/tiny --model models/tiny-f16.gguf --model models/tiny-q5_k_m.gguf \
		--json runs/bench_inference.json

# Data: decision windows (the shipped datasets/decision is this target's output, seed 0) and SFT sets.
# The MPC set needs the oracle cache of the Grand Tour (make oracle).
data:
	$(BIN)/rxr generate-decision-dataset --out datasets/decision --seed 0
	$(BIN)/rxr generate-sft-dataset --role decision --out runs/sft/decision_rules.jsonl
	$(BIN)/rxr generate-sft-dataset --role mpc --teacher oracle --track grand_tour --out runs/sft/mpc_oracle.jsonl

# The simulation-grounded teacher and ceiling (about 10-15 minutes per track on 2 cores).
oracle:
	$(BIN)/rxr oracle --track grand_tour --budget 1200
	$(BIN)/rxr eval-control --model oracle --track grand_tour --json runs/oracle_grand_tour_eval.json

clean:
	rm -rf runs .pytest_cache
