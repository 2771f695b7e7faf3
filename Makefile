# rig — one-command set-up. `make demo` runs the main job, `make test` the suite, `make firmware` the board's host builds.
PY      ?= python3
VENV    ?= .venv
BIN     := $(VENV)/bin
OUT     ?= out

.PHONY: demo test replay-ci logs install install-dev firmware clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

install: $(BIN)/python
	$(BIN)/python -m pip install -q -e .

install-dev: $(BIN)/python
	$(BIN)/python -m pip install -q -e '.[dev]'

demo: install
	$(BIN)/rig demo --out $(OUT) --overwrite

firmware:
	$(MAKE) -C firmware

test: install-dev firmware
	$(BIN)/python -m pytest -q -n 2   # includes tests/runtime/test_replay_ci.py: the same replays as `make replay-ci`

replay-ci: install
	$(BIN)/rig replay-ci --logs logs

logs: install   # deliberate: rewrites every reference log (logs/regenerate.py says which and how)
	$(BIN)/python logs/regenerate.py

clean:
	rm -rf $(OUT) .pytest_cache
	$(MAKE) -C firmware clean
