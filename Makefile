# SPDX-License-Identifier: Apache-2.0
# FCEV distributed test platform: one-command setup, build, test and demo.
#
#   make test   set up (if needed) and run every unit and system test
#   make demo   set up (if needed) and run the demonstration
#
# Setup is idempotent: the venv is rebuilt only when requirements.lock or the
# setup tools change, the workspace only when a file under src/ changes.

PYTHON ?= python3.11
VENV := .venv
VENV_STAMP := $(VENV)/.fcev-ready
BUILD_STAMP := install/.fcev-built
SRC_FILES := $(shell find src -type f -not -path '*/__pycache__/*' -not -name '*.pyc' 2>/dev/null)
RUN := tools/run
# Test workers (pytest-xdist; the schedule is in conftest.py): one per core. A real-time
# two-host run takes about one core; with 3 or 4 workers on 2 cores the load average
# reached 10-20 and the timing of the two-host and secured runs failed.
TEST_WORKERS ?= 2

.PHONY: all venv build system test demo bench lock clean distclean

all: build

venv: $(VENV_STAMP)

$(VENV_STAMP): requirements.lock tools/setup_venv.sh tools/repair_ros_wheels.py
	PYTHON=$(PYTHON) tools/setup_venv.sh $(VENV)

build: $(BUILD_STAMP)

$(BUILD_STAMP): $(VENV_STAMP) $(SRC_FILES)
	tools/build.sh

# System packages (Debian's chromium for the report's browser test); a no-op when present.
system:
	tools/setup_system.sh

test: system $(BUILD_STAMP)
	$(RUN) python -m pytest -n $(TEST_WORKERS) --dist loadgroup --no-loadscope-reorder $(PYTEST_ARGS)

demo: system $(BUILD_STAMP)
	$(RUN) python tools/demo.py

bench: $(BUILD_STAMP)
	$(RUN) sh -c 'for b in bench/*.py; do echo "== $$b"; python "$$b" || exit 1; done'

# Refresh the pinned set from requirements.in (needs the registries).
lock:
	rm -rf .venv-lock
	$(PYTHON) -m venv .venv-lock
	.venv-lock/bin/pip install --upgrade pip
	.venv-lock/bin/pip install -r requirements.in
	.venv-lock/bin/python tools/lock.py > requirements.lock
	rm -rf .venv-lock

clean:
	rm -rf build install log

distclean: clean
	rm -rf $(VENV) .cache results
