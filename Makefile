# The first python3 of 3.11 to 3.13 on the PATH (python3 itself when it is one); override with PYTHON=...
PYTHON ?= $(shell for p in python3 python3.13 python3.12 python3.11; do \
	if $$p -c 'import sys; sys.exit(not (3, 11) <= sys.version_info[:2] <= (3, 13))' >/dev/null 2>&1; then \
	echo $$p; break; fi; done)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# the tests that need no real-time run: every law, plant, device, config and engine test (test-fast)
FAST_TESTS := tests/hil/control tests/hil/plant tests/hil/device tests/hil/analysis tests/hil/test_config.py \
	tests/hil/net/test_wire.py tests/hil/runtime/test_delay_line.py tests/hil/runtime/test_master.py \
	tests/hil/runtime/test_slave.py tests/hil/runtime/test_safe_hold.py tests/hil/can402/test_can402_sdo.py \
	tests/hil/can402/test_can402_sync.py tests/teleop/test_engine.py tests/teleop/test_engine_regression.py \
	tests/teleop/test_engine_outage.py tests/teleop/test_engine_discrete.py tests/teleop/test_scenario.py \
	tests/teleop/test_sweep_grid.py

.PHONY: demo test test-fast lint bench clean

$(STAMP): pyproject.toml
	@test -n "$(PYTHON)" || { echo "make: no Python 3.11 to 3.13 found (python3, python3.13, python3.12, python3.11); give one with PYTHON=..." >&2; exit 2; }
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/teleop demo --delay-ms 200 --duration 20

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q $(FAST_TESTS)

bench: $(STAMP)
	$(BIN)/python bench/simulate_speed.py

clean:
	rm -rf $(VENV) runs
