# auv-edge: `make demo` and `make test` set the virtual environment up themselves.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: setup peers demo test lint bench bench-quick clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	touch $(STAMP)

setup: $(STAMP)

# the sim's camera at 5 frames/s from a pre-rendered clip: the rate shown is the pipeline's
demo: $(STAMP)
	$(VENV)/bin/auv-edge run --frames 60 --set camera.sim.clip=60 --set camera.fps=5

# the independent peers the integration tests talk to: Foxglove's TypeScript MCAP reader and
# WebSocket client (npm), MAVProxy in a venv of its own. Without npm those tests skip, saying so
PEERS := tests/integration/mcap_ts/node_modules/.package-lock.json \
         tests/integration/live_ts/node_modules/.package-lock.json .venv-mavproxy/bin/mavproxy.py

tests/integration/%/node_modules/.package-lock.json: tests/integration/%/package-lock.json
	@if command -v npm >/dev/null; then npm ci --prefix tests/integration/$* --no-audit --no-fund --silent; \
	else echo "npm absent: the tests of tests/integration/$* will skip"; fi

.venv-mavproxy/bin/mavproxy.py: deploy/mavproxy-venv.sh
	bash deploy/mavproxy-venv.sh

peers: $(PEERS)

test: $(STAMP) peers
	$(PY) -m pytest

# vermin: requires-python says >= 3.10, so no newer syntax or stdlib module goes unguarded
# (tomllib: as edge.core.config imports it); only 3.11 may be installed where this runs
lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy
	$(VENV)/bin/lint-imports
	$(VENV)/bin/vermin --target=3.10- --no-tips --violations edge firmware_interface models

# the benchmarks of BENCHMARKS.md (bench/run.py, a registry): `make bench` the default set at
# full size (speed, memory, CNN speed, accuracy); bench-quick every one in a small mode (CI)
bench: $(STAMP)
	$(PY) -m bench.run

bench-quick: $(STAMP)
	$(PY) -m bench.run --quick

clean:
	rm -rf $(VENV) build *.egg-info
