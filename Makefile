# AssistDLO. `make demo` and `make test` are the whole set-up on a fresh Debian/Ubuntu machine:
#  1. scripts/sysdeps.sh installs the missing system packages of .ci/apt-packages.txt (as root, or
#     with password-less sudo); otherwise it names them and the command to run, and stops when a
#     required one is missing, before anything is installed Python-side;
#  2. .venv is made from Debian's /usr/bin/python3 with system site-packages where it exists (so
#     Debian's ROS 1 rospy imports), otherwise from the first python3 on PATH;
#  3. every Python package is installed from requirements.lock (exact versions, hashes), then
#     AssistDLO itself, editable, without resolving anything.
# `make lock` refreshes the lock after a change of pyproject.toml (keeping the other pins);
# `make lock-upgrade` bumps every pin to the newest release the ranges allow. `make test-latest`
# runs the suite against the newest releases, unpinned, in .venv-latest.
SHELL := /bin/bash
VENV ?= .venv
LATEST_VENV ?= .venv-latest
LOCK := requirements.lock
PYTHON ?= $(shell test -x /usr/bin/python3 && echo /usr/bin/python3 || command -v python3)
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# the installer and the lock tool are pinned too
PIP_VERSION := 25.3
UV_VERSION := 0.13.15
LOCK_FLAGS := --extra test --universal --python-version 3.10 --generate-hashes \
	--custom-compile-command "make lock" --quiet
export MUJOCO_GL ?= osmesa
export PYOPENGL_PLATFORM ?= osmesa

.PHONY: demo test test-latest lint bench sysdeps sysdeps-auto lock lock-upgrade clean install insilico insilico-sensitivity

install: $(STAMP)

sysdeps-auto:
	@scripts/sysdeps.sh

$(STAMP): pyproject.toml $(LOCK) | sysdeps-auto
	test -x $(PY) || $(PYTHON) -m venv --system-site-packages $(VENV)
	$(PY) -m pip install -q pip==$(PIP_VERSION)
	$(PY) -m pip install -q --require-hashes -r $(LOCK)
	$(PY) -m pip install -q --no-deps --no-build-isolation -e .
	touch $(STAMP)

demo: sysdeps-auto $(STAMP)
	$(VENV)/bin/assistdlo demo --out reports

test: sysdeps-auto $(STAMP)
	$(PY) -m pytest -q

# The suite against the newest releases the pyproject ranges allow (no lock), in its own venv:
# it catches breakage from new releases before the lock is bumped with `make lock-upgrade`.
test-latest: sysdeps-auto
	rm -rf $(LATEST_VENV)
	$(PYTHON) -m venv --system-site-packages $(LATEST_VENV)
	$(LATEST_VENV)/bin/python -m pip install -q --upgrade pip
	$(LATEST_VENV)/bin/python -m pip install -q --upgrade --upgrade-strategy eager -e '.[test]'
	$(LATEST_VENV)/bin/python -m pip freeze --exclude-editable > $(LATEST_VENV)/resolved.txt
	@echo "resolved unpinned (differences from $(LOCK)):"; \
	$(LATEST_VENV)/bin/python scripts/lockdiff.py $(LOCK) $(LATEST_VENV)/resolved.txt || true
	ASSISTDLO_UNLOCKED=1 $(LATEST_VENV)/bin/python -m pytest -q -p no:cacheprovider

lock: $(STAMP)
	$(PY) -m pip install -q uv==$(UV_VERSION)
	$(VENV)/bin/uv pip compile pyproject.toml $(LOCK_FLAGS) -o $(LOCK)

lock-upgrade: $(STAMP)
	$(PY) -m pip install -q uv==$(UV_VERSION)
	$(VENV)/bin/uv pip compile pyproject.toml $(LOCK_FLAGS) --upgrade -o $(LOCK)

# The bundled in-silico study: simulate the design (resumable), report like a lab, copy the
# report into docs/insilico/. INSILICO_DESIGN=data/insilico/reduced.toml for the reduced one.
INSILICO_DESIGN ?= data/insilico/default.toml
INSILICO_OUT ?= reports/insilico
insilico: $(STAMP)
	MUJOCO_GL=osmesa PYOPENGL_PLATFORM=osmesa $(VENV)/bin/assistdlo study simulate --design $(INSILICO_DESIGN) --out $(INSILICO_OUT)/runs --workers 2
	MUJOCO_GL=osmesa PYOPENGL_PLATFORM=osmesa $(VENV)/bin/assistdlo study report $(INSILICO_OUT)/runs --out $(INSILICO_OUT)/report --workers 2 \
	   $(if $(wildcard docs/insilico/sensitivity.md),--sensitivity docs/insilico/sensitivity.md)
	mkdir -p docs/insilico
	cp $(INSILICO_OUT)/report/report.md $(INSILICO_OUT)/report/trials.csv $(INSILICO_OUT)/report/tables.csv \
	   $(INSILICO_OUT)/report/directions.csv $(INSILICO_OUT)/report/disturbance.csv \
	   $(INSILICO_OUT)/report/adaptive_vs_fixed.csv $(INSILICO_OUT)/report/fig_*.png docs/insilico/

# Each frozen per-mode assumption halved and doubled (docs/insilico/sensitivity.*).
INSILICO_SENSITIVITY ?= data/insilico/sensitivity.toml
insilico-sensitivity: $(STAMP)
	MUJOCO_GL=osmesa PYOPENGL_PLATFORM=osmesa $(PY) -m assistdlo.study.sensitivity --design $(INSILICO_SENSITIVITY) \
	   --out $(INSILICO_OUT)/sensitivity --workers 2
	mkdir -p docs/insilico
	cp $(INSILICO_OUT)/sensitivity/sensitivity.csv $(INSILICO_OUT)/sensitivity/sensitivity.md docs/insilico/

lint: $(STAMP)
	$(VENV)/bin/ruff check assistdlo tests benchmarks scripts

bench: $(STAMP)
	for b in benchmarks/*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

# Debian/Ubuntu system packages (as root, or with password-less sudo): see .ci/apt-packages.txt
sysdeps:
	scripts/sysdeps.sh

clean:
	rm -rf $(VENV) $(LATEST_VENV) build *.egg-info .pytest_cache .ruff_cache
