# Every target works from a fresh clone: `make setup` is a prerequisite of the others.
SHELL := /bin/bash
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl
RUNS ?= $(CURDIR)/runs
export YOTO_RUNS := $(RUNS)

.PHONY: setup system-deps demo test ui bench clean

setup: $(STAMP)

# Debian packages: libusb for open3d, EGL/Mesa for offscreen MuJoCo, ffmpeg for video.
system-deps:
	@bash scripts/install_system_deps.sh

$(STAMP): pyproject.toml scripts/install_system_deps.sh
	@$(MAKE) --no-print-directory system-deps
	@test -x $(BIN)/python || $(PY) -m venv $(VENV) || python3 -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	# torch first: the pinned CPU wheel on disk; anything else would pull a CUDA build.
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e '.[test]'
	@touch $(STAMP)

demo: setup
	$(BIN)/yoto demo --task pull_drawer --profile quick --runs $(RUNS)

test: setup
	$(BIN)/python -m pytest -q

ui: setup
	@mkdir -p $(CURDIR)/dagster_home
	@test -f $(CURDIR)/dagster_home/dagster.yaml || cp deploy/dagster.sqlite.yaml $(CURDIR)/dagster_home/dagster.yaml
	DAGSTER_HOME=$(CURDIR)/dagster_home $(BIN)/dagster dev -w workspace.yaml -h 127.0.0.1 -p 3000

bench: setup
	$(BIN)/python benchmarks/sim_speed.py
	$(BIN)/python benchmarks/oracle.py

clean:
	rm -rf $(VENV) runs .pytest_cache
