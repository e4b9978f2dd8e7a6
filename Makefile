# AssistDLO: `make demo` and `make test` create .venv on first use.
# The venv uses Debian's /usr/bin/python3 with system site-packages where it exists,
# so Debian's ROS 1 (rospy) is importable; otherwise the first python3 on PATH.
SHELL := /bin/bash
VENV ?= .venv
PYTHON ?= $(shell test -x /usr/bin/python3 && echo /usr/bin/python3 || command -v python3)
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= osmesa
export PYOPENGL_PLATFORM ?= osmesa

.PHONY: demo test lint bench sysdeps clean install

install: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv --system-site-packages $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/assistdlo demo --out reports

test: $(STAMP)
	$(PY) -m pytest -q

lint: $(STAMP)
	$(VENV)/bin/ruff check assistdlo tests benchmarks

bench: $(STAMP)
	for b in benchmarks/*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

# Debian/Ubuntu system packages (needs root): see .ci/apt-packages.txt
sysdeps:
	apt-get update && apt-get install -y --no-install-recommends $$(grep -v '^#' .ci/apt-packages.txt | xargs)

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .ruff_cache
