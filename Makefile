# piezo_ros: everything a fresh machine needs comes from these targets.
#   make demo   - set up (if needed) and run the grasp-hold-release demo
#   make test   - set up (if needed), lint, and run the whole test suite
#   make lint   - ruff (check + format --check) and mypy (config: ruff.toml, mypy.ini)
#   make bench  - benchmarks -> bench_output/*.json
SHELL := /bin/bash
VENV  ?= .venv
PY    := $(VENV)/bin/python
STAMP := $(VENV)/.piezo-deps-stamp
# The colcon workspace's environment (PYTHONPATH, LD_LIBRARY_PATH, AMENT_PREFIX_PATH).
ROS_ENV := source tools/env.sh &&

.PHONY: setup venv build lint demo demo-stage test bench bench-core bench-control bench-diagnose bench-graph bench-monitor bench-redesign soak clean

setup: build

venv: $(STAMP)
$(STAMP): requirements.txt requirements-build.txt requirements-test.txt tools/repair_ros_wheels.py
	@test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check -r requirements.txt -r requirements-build.txt -r requirements-test.txt
	$(PY) tools/repair_ros_wheels.py $(VENV)
	@touch $@

build: $(STAMP)
	@source tools/venv_env.sh && colcon --log-base log build --symlink-install --base-paths . msg_defs \
	    --build-base build --install-base install --event-handlers console_direct- summary- >log/colcon-build.txt 2>&1 \
	    || { tail -40 log/colcon-build.txt; exit 1; }
	@echo "colcon build: piezo_msgs and piezo_ros installed in install/"

demo: setup
	$(ROS_ENV) python -m piezo_ros.demo            # composed; --processes: one process per node

demo-stage: setup
	$(ROS_ENV) python -m piezo_ros.demo_stage

lint: setup
	$(ROS_ENV) ruff check . && ruff format --check . && mypy

test: setup lint
	$(ROS_ENV) python tools/run_tests.py

bench: setup bench-core bench-control bench-diagnose bench-graph bench-monitor bench-redesign
bench-core: setup
	$(ROS_ENV) python -m piezo_ros.bench.core
bench-control: setup
	$(ROS_ENV) python -m piezo_ros.bench.control
bench-diagnose: setup
	$(ROS_ENV) python -m piezo_ros.bench.diagnose
bench-graph: setup
	$(ROS_ENV) python -m piezo_ros.bench.graph
bench-monitor: setup
	$(ROS_ENV) nice -n 10 python -m piezo_ros.bench.monitor
bench-redesign: setup
	$(ROS_ENV) nice -n 10 python -m piezo_ros.bench.redesign
.PHONY: bench-diagnose-batch bench-ident-experiment
bench-ident-experiment: setup
	$(ROS_ENV) nice -n 10 python -m piezo_ros.bench.ident_experiment
bench-diagnose-batch: setup
	$(ROS_ENV) nice -n 10 python -m piezo_ros.bench.diagnose_batch
soak: setup
	$(ROS_ENV) python -m piezo_ros.bench.soak

clean:
	rm -rf build install log bench_output demo_output
