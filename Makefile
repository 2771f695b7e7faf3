# rig — one-command set-up. `make demo` runs the main job, `make test` the suite, `make firmware` the board's host builds.
PY      ?= python3
VENV    ?= .venv
BIN     := $(VENV)/bin
OUT     ?= out

.PHONY: demo test logs install install-dev firmware clean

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
	$(BIN)/python -m pytest -q -n 2

logs: install
	$(BIN)/rig run sweep --rig rigs/helicopter.toml --backend lockstep --set rate_hz=10 \
	    --set plant.noise_std=0.001 --set plant.seed=3 --out logs/helicopter-sweep.mcap --overwrite

clean:
	rm -rf $(OUT) .pytest_cache
	$(MAKE) -C firmware clean
