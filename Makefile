# `make train` and `make test` each set up .venv (once, and again when pyproject.toml changes; the set-up also
# compiles the env's kernels), then run.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: train test notebooks format setup clean

setup: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[train,replay,video,human,notebooks,export,sweep,dev,rllib]'
	$(BIN)/python -m ipykernel install --sys-prefix --name python3 >/dev/null
	$(BIN)/python -m quadcopter_env.first_use  # compile the kernels now, so the first gym.make is fast
	touch $(STAMP)

# The main job: train a hover policy with the shipped config, evaluate it, write its replay.
train: $(STAMP)
	$(BIN)/python -m agents.train --config configs/ppo_hover.yaml --replay

# Lint, then every test (physics, env, vector env, training, export, replay, notebooks).
test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/python -m pytest

# Re-execute the notebooks and save them with their outputs, in the form tests/test_notebooks.py checks.
notebooks: $(STAMP)
	$(BIN)/python tests/test_notebooks.py

format: $(STAMP)
	$(BIN)/ruff check --fix .
	$(BIN)/ruff format .

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
