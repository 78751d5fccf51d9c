# voxinspect: `make demo` and `make test` set up everything they need (apt packages, .venv) and run.
SHELL := /bin/bash
# libusb-1.0-0: open3d's library links it (present on a desktop, not in a minimal Debian)
APT_PACKAGES := freecad xvfb poppler-utils cloudcompare libusb-1.0-0
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.voxinspect-setup
# The venv's base interpreter: the system's, whose numpy/scipy/matplotlib/lxml FreeCAD is built against.
SYSTEM_PYTHON := /usr/bin/python3
# These stay the system's: make setup pins them to the versions $(SYSTEM_PYTHON) has (requirements.txt has ranges).
SYSTEM_PINNED := numpy scipy matplotlib lxml

.PHONY: setup apt demo test test-freecad1 bench install-workbench clean

setup: apt $(STAMP)

# apt packages are checked every time (cheap), installed only when missing.
apt:
	@missing=""; for p in $(APT_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  echo "installing apt packages:$$missing"; \
	  apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q $$missing; \
	fi

$(STAMP): requirements.txt constraints.txt pyproject.toml
	@test -x $(VENV)/bin/pip || $(SYSTEM_PYTHON) -m venv --system-site-packages --clear $(VENV)
	@{ $(SYSTEM_PYTHON) -I tools/system_pins.py $(SYSTEM_PINNED) && grep -v '^#' constraints.txt; } > $(VENV)/constraints.txt
	$(VENV)/bin/pip install -q --disable-pip-version-check -c $(VENV)/constraints.txt -r requirements.txt
	$(VENV)/bin/pip install -q --disable-pip-version-check --no-deps --no-build-isolation -e .
	@touch $(STAMP)

demo: setup
	$(PY) -m freecad_voxinspect.demo --out demo-out

# The suite runs on TEST_JOBS processes (pytest-xdist), each test module on one of them (its fixtures built once);
# one BLAS/OpenMP thread each, so the processes do not wait on each other's spinning math threads. 3 on this
# 2-core machine: the third fills the time the others wait on FreeCAD, Xvfb and worker subprocesses (11.4 min
# against 14.6 min with 2, measured while another job ran, and 22.4 min with 1).
TEST_JOBS ?= 3
test: setup
	OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 $(PY) -m pytest -q -p no:cacheprovider -n $(TEST_JOBS) --dist loadfile tests

# The FreeCAD tests under FreeCAD 1.0 / Python 3.13, in a Debian 13 root built once under ~/.cache/voxinspect
# (debootstrap; needs root). See tools/freecad1/run.sh.
test-freecad1:
	bash tools/freecad1/run.sh

bench: setup
	nice -n 5 $(PY) bench/segment.py
	nice -n 5 $(PY) bench/inspect.py
	nice -n 5 $(PY) bench/plan.py
	nice -n 5 $(PY) bench/batch.py

install-workbench: setup
	$(PY) -m freecad_voxinspect.install

clean:
	rm -rf $(VENV) demo-out tests/artifacts
