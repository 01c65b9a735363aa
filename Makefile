# Two commands set everything up on a fresh machine: `make demo` and `make test`.
#
# The venv's Python: PYTHON=... when given, else the first of PYTHON_CANDIDATES on PATH that is
# 3.11, 3.12 or 3.13 (requires-python in pyproject.toml; ROS 2 Jazzy's is 3.12).
PYTHON_CANDIDATES := python3.11 python3.12 python3.13 python3
PYTHON_OK := import sys; sys.exit(not (3, 11) <= sys.version_info[:2] < (3, 14))
ifeq ($(origin PYTHON), undefined)
PYTHON := $(shell for p in $(PYTHON_CANDIDATES); do \
  command -v $$p >/dev/null 2>&1 && $$p -c '$(PYTHON_OK)' >/dev/null 2>&1 && { echo $$p; break; }; \
  done)
endif
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
DEMO_OUT ?= runs/demo

.PHONY: demo test lint format bench clean kernel-tools arm64-tools browser-tools gamepad-tools python-info

# Fails with what to do when no suitable Python was found, or the one named is unsuitable.
define need_python
	test -n "$(PYTHON)" || { echo "make: no Python 3.11, 3.12 or 3.13 on PATH (tried: $(PYTHON_CANDIDATES)). Install one (Debian 12: apt install python3.11-venv; Ubuntu 24.04: apt install python3.12-venv) or name it: make PYTHON=/path/to/python3.12" >&2; exit 1; }; \
	command -v $(PYTHON) >/dev/null 2>&1 || { echo "make: PYTHON=$(PYTHON): no such command" >&2; exit 1; }; \
	$(PYTHON) -c '$(PYTHON_OK)' 2>/dev/null || { echo "make: PYTHON=$(PYTHON) is '$$($(PYTHON) --version 2>&1 | head -n 1)'; edgedrive needs Python 3.11, 3.12 or 3.13" >&2; exit 1; }
endef

$(STAMP): pyproject.toml
	@if [ ! -x $(PY) ]; then \
	  $(need_python); \
	  echo "creating $(VENV) with $(PYTHON): $$($(PYTHON) --version 2>&1) at $$(command -v $(PYTHON))"; \
	  $(PYTHON) -m venv $(VENV) || exit 1; \
	fi
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[train,dev,ros,web,cloud,cloud-test,ray,hardware,view,lerobot]'
	tools/build-msgs $(VENV)
	@touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/edgedrive demo --out $(DEMO_OUT)

# The suite runs in a network namespace with only loopback (tools/loopback-only), so no DDS
# discovery packet of the ROS tests can leave this machine. EDGEDRIVE_STRICT_SKIPS=1: a skip that
# is not on the suite's list of meant skips (tests/conftest.py: hardware this machine lacks) fails
# the run, so a set-up that make itself does cannot fail quietly.
test: $(STAMP) kernel-tools arm64-tools browser-tools gamepad-tools
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	EDGEDRIVE_STRICT_SKIPS=1 tools/loopback-only $(PY) -m pytest -n 2 --dist loadgroup -q --durations=30

# The kernel-path tests (tests/kernel_paths.py) emulate other CPUs with Debian's qemu-user-static:
# installed here where root can; elsewhere those tests skip and say why.
kernel-tools:
	@command -v qemu-x86_64-static >/dev/null || { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null \
	  && apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq qemu-user-static >/dev/null; } \
	  || echo "qemu-user-static is not installed: the kernel-path tests will be skipped"
	@command -v ip >/dev/null || { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null \
	  && apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq iproute2 >/dev/null; } \
	  || echo "iproute2 (ip) is not installed: the tests run outside a network namespace and the ROS tests skip"

# The ARM64 kernel-path tests run an emulated aarch64 Python (../shared/tools/arm64-python). Its
# first use downloads (apt, pip), which cannot work inside the loopback-only namespace: set it up
# here, before. Needs root and the tool (a clone with ../shared/ beside it); elsewhere they skip.
# A second one holds the robot-only install's wheels (tests/test_arm64_robot.py), in a root of its
# own: the tool installs EXTRA_WHEELS only at set-up.
ARM64_PYTHON ?= ../shared/tools/arm64-python
ARM64_ROBOT_WHEELS := opencv-python-headless pyyaml pydantic smbus2
arm64-tools: kernel-tools
	@if [ -x $(ARM64_PYTHON) ] && [ "$$(id -u)" = 0 ]; then $(ARM64_PYTHON) --setup \
	  && ARM64_ROOT=/tmp/arm64-robot EXTRA_WHEELS="$(ARM64_ROBOT_WHEELS)" $(ARM64_PYTHON) --setup; \
	  else echo "no $(ARM64_PYTHON) or not root: the ARM64 kernel-path tests will be skipped"; fi

# The gamepad's evdev path: evdev builds from source (a C compiler, the Python headers and
# linux/input.h); where that fails, evdev-binary is the same module as an x86_64 wheel.
gamepad-tools: $(STAMP)
	@$(PY) -c 'import evdev' 2>/dev/null || $(PY) -m pip install --quiet 'evdev>=1.6' \
	  || $(PY) -m pip install --quiet evdev-binary \
	  || echo "evdev could not be installed (pip install evdev): the gamepad's evdev tests will be skipped"

# The browser tests (tests/browser) drive Debian's chromium with Playwright (never Playwright's
# own browser download): installed here where root can; elsewhere they skip and say why.
browser-tools:
	@command -v chromium >/dev/null || { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null \
	  && apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; } \
	  || echo "chromium is not installed (apt install chromium, as root): the browser tests will be skipped"

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

format: $(STAMP)
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --fix .

bench: $(STAMP)
	$(PY) benchmarks/run_all.py

# Which Python a new venv would be made with (and why not, when none fits).
python-info:
	@$(need_python); echo "$(PYTHON): $$($(PYTHON) --version 2>&1) at $$(command -v $(PYTHON))"

clean:
	rm -rf $(VENV) runs build *.egg-info
