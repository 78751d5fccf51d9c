# voxinspect: `make demo` and `make test` set up everything they need (apt packages, .venv) and run.
SHELL := /bin/bash
APT_PACKAGES := freecad xvfb poppler-utils cloudcompare
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.voxinspect-setup
NUMPY_PIN := numpy==1.24.2

.PHONY: setup apt demo test bench install-workbench clean

setup: apt $(STAMP)

# apt packages are checked every time (cheap), installed only when missing.
apt:
	@missing=""; for p in $(APT_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  echo "installing apt packages:$$missing"; \
	  apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q $$missing; \
	fi

$(STAMP): requirements.txt pyproject.toml
	@test -x $(VENV)/bin/pip || /usr/bin/python3 -m venv --system-site-packages --clear $(VENV)
	@echo "$(NUMPY_PIN)" > $(VENV)/constraints.txt
	$(VENV)/bin/pip install -q --disable-pip-version-check -c $(VENV)/constraints.txt -r requirements.txt
	$(VENV)/bin/pip install -q --disable-pip-version-check --no-deps --no-build-isolation -e .
	@touch $(STAMP)

demo: setup
	$(PY) -m freecad_voxinspect.demo --out demo-out

test: setup
	$(PY) -m pytest -q -p no:cacheprovider tests

bench: setup
	nice -n 5 $(PY) bench/segment.py
	nice -n 5 $(PY) bench/inspect.py
	nice -n 5 $(PY) bench/plan.py
	nice -n 5 $(PY) bench/batch.py

install-workbench: setup
	$(PY) -m freecad_voxinspect.install

clean:
	rm -rf $(VENV) demo-out tests/artifacts
