# Two commands do all the set-up on a fresh machine: `make up` and `make test`.
PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin
TORCH  ?= torch==2.13.0

.PHONY: up imitate test lint format bench clean

$(BIN)/.installed: pyproject.toml Makefile
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	# torch first and pinned: on a machine without a GPU this is the CPU build (never a
	# multi-GB CUDA download); the project's own `torch>=` range is then already met.
	$(BIN)/python -m pip install -q $(TORCH)
	$(BIN)/python -m pip install -q -e '.[dev]'
	touch $@

# the recipe that won bench/bench_learning.py (docs/RESULTS.md "Learning"); `oda up` alone: the thesis's
up: $(BIN)/.installed
	$(BIN)/oda up --recipe fast

# the recipe whose policies fly best bare (docs/RESULTS.md "Imitation first"): planner
# flights, a clone, three DAgger rounds, all on the depth service's frames and with the map
# memory, then DQN, Double and Dueling trained offline on those files by TD + the cloning
# loss (about 2.4 h here: run on 2026-12-18 with --td dueling, 78 min for the recordings
# and clones, then about 21 min a TD run; the shipped *-mem-ce64 nets learnt from files
# recorded without the memory, added afterwards by `oda demos remember`, where here the
# DAgger students fly with it); resumable.
# Then: oda eval runs/imitate/td-dqn.safetensors --depth svc (or clone-3, td-dueling, td-double)
imitate: $(BIN)/.installed
	$(BIN)/oda imitate runs/imitate --depth svc --flights 500 --rounds 3 --round-flights 500 \
	    --memory 16 --td dqn,double,dueling

test: $(BIN)/.installed
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/lint-imports
	$(BIN)/python -m pytest -q

lint: $(BIN)/.installed
	$(BIN)/ruff check --fix .
	$(BIN)/ruff format .

# bench_learning.py is left out: it trains for CPU-hours (and wants `pip install -e .[bench]`)
bench: $(BIN)/.installed
	for b in bench/bench_*.py; do \
	  case $$b in *bench_learning.py) continue;; esac; $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .ruff_cache
