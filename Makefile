# Every target works from a fresh clone: `make setup` is a prerequisite of the others.
SHELL := /bin/bash
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl
RUNS ?= $(or $(YOTO_RUNS),$(CURDIR)/runs)
export YOTO_RUNS := $(RUNS)
# Persistent Dagster instance shared by `make demo` and `make ui` (sqlite storage, deploy/dagster.sqlite.yaml).
DAGSTER_HOME_DIR ?= $(or $(DAGSTER_HOME),$(CURDIR)/dagster_home)
TASK_SPECS ?= $(or $(YOTO_TASK_SPECS),$(CURDIR)/task_specs)
TASK ?= pull_drawer
PROFILE ?= quick
METHODS ?= bidp
UI_HOST ?= 127.0.0.1
UI_PORT ?= 3000

.PHONY: setup system-deps dagster-home demo test ui bench clean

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

dagster-home:
	@mkdir -p $(DAGSTER_HOME_DIR)
	@test -f $(DAGSTER_HOME_DIR)/dagster.yaml || cp deploy/dagster.sqlite.yaml $(DAGSTER_HOME_DIR)/dagster.yaml

# Materializes every asset of the $(TASK) group; prints where the results are (runs/$(TASK)/...).
demo: setup dagster-home
	DAGSTER_HOME=$(DAGSTER_HOME_DIR) YOTO_TASK_SPECS=$(TASK_SPECS) \
	  $(BIN)/python scripts/demo.py --task $(TASK) --profile $(PROFILE) --methods $(METHODS) --runs $(RUNS)

test: setup
	$(BIN)/python -m pytest -q

ui: setup dagster-home
	DAGSTER_HOME=$(DAGSTER_HOME_DIR) YOTO_TASK_SPECS=$(TASK_SPECS) \
	  $(BIN)/dagster dev -w workspace.yaml -h $(UI_HOST) -p $(UI_PORT)

bench: setup
	$(BIN)/python benchmarks/sim_speed.py
	$(BIN)/python benchmarks/oracle.py

clean:
	rm -rf $(VENV) runs .pytest_cache
