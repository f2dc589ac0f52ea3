# ppsr_ros — set-up, tests, demo and benchmarks inside a project-local virtual environment.
#
#   make setup   create/reuse .venv, install the pinned requirements, build ppsr_msgs into it,
#                install ppsr_ros (editable)
#   make test    setup + the whole test suite (two workers, PYTEST_WORKERS), DDS confined to loopback on domains of
#                the run's own
#   make bench   every script under benchmarks/ -> results/benchmarks.json and .md (MODEL=m.npz: your model's
#                live step, latency and evaluation)
#   make demo    record, learn, plan, evaluate and drive the robot live (PRESET=default|paper|tiny)
#
# Re-running is cheap: each step leaves a stamp in .venv and reruns only when its inputs changed.

SHELL := /bin/bash
PYTHON ?= python3
VENV ?= .venv
VPY := $(VENV)/bin/python
ABS_VENV = $(abspath $(VENV))
MSG_SRC := $(shell find msg_defs/ppsr_msgs -type f \( -name '*.msg' -o -name '*.srv' -o -name CMakeLists.txt -o -name package.xml \))
PKG_SRC := setup.py setup.cfg package.xml

# Every run gets a DDS domain of its own (1..100) and discovery stays on loopback.
ROS_DOMAIN_ID ?= $(shell $(PYTHON) -c 'import os; print(os.getpid() % 100 + 1)')
export ROS_DOMAIN_ID
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export PYTHONDONTWRITEBYTECODE := 1

PYTEST_ARGS ?=
# the test files over this many pytest-xdist workers, a file at a time (its module fixtures built once); 0: in this process
PYTEST_WORKERS ?= 2
PRESET ?= default

.PHONY: setup test lint demo bench clean-venv

setup: $(VENV)/.stamp-pkg

$(VPY):
	$(PYTHON) -m venv $(VENV)

$(VENV)/.stamp-deps: requirements.txt requirements-core.txt | $(VPY)
	$(VPY) -m pip install --quiet --disable-pip-version-check -r requirements.txt
	touch $@

# ppsr_msgs: ament_cmake + rosidl, built with the wheels' toolchain and installed into the venv.
$(VENV)/.stamp-msgs: $(MSG_SRC) $(VENV)/.stamp-deps
	rm -rf build/ppsr_msgs && mkdir -p build
	export AMENT_PREFIX_PATH=$(ABS_VENV) PATH=$(ABS_VENV)/bin:$$PATH && \
	cmake -S msg_defs/ppsr_msgs -B build/ppsr_msgs -G Ninja --log-level=WARNING \
	  -DCMAKE_INSTALL_PREFIX=$(ABS_VENV) -DCMAKE_PREFIX_PATH=$(ABS_VENV) \
	  -DPython3_EXECUTABLE=$(ABS_VENV)/bin/python -DBUILD_TESTING=OFF > build/ppsr_msgs.configure.log 2>&1 \
	  || { cat build/ppsr_msgs.configure.log; exit 1; } && \
	cmake --build build/ppsr_msgs > build/ppsr_msgs.build.log 2>&1 || { tail -50 build/ppsr_msgs.build.log; exit 1; } && \
	cmake --install build/ppsr_msgs > build/ppsr_msgs.install.log 2>&1
	$(VPY) -c 'import ppsr_msgs.msg, ppsr_msgs.srv'
	touch $@

$(VENV)/.stamp-pkg: $(PKG_SRC) $(VENV)/.stamp-msgs
	$(VPY) -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e .
	touch $@

test: setup
	@echo "ROS_DOMAIN_ID=$$ROS_DOMAIN_ID ROS_AUTOMATIC_DISCOVERY_RANGE=$$ROS_AUTOMATIC_DISCOVERY_RANGE"
	$(VPY) -m pytest -n $(PYTEST_WORKERS) --dist loadfile $(PYTEST_ARGS)

demo: setup
	$(VPY) -m ppsr_ros.demo --preset $(PRESET)

bench: setup
	$(VPY) benchmarks/run_all.py $(if $(MODEL),--model $(MODEL))

lint: setup
	$(VENV)/bin/ruff check ppsr_ros sim_nodes benchmarks tests

clean-venv:
	rm -rf $(VENV) build
