"""Dagster code location of the YOTO pipeline (workspace.yaml -> module assets_defs).

Only orchestration lives here; the work is done by yoto_pipeline. `defs` holds one asset group per
task file in $YOTO_TASK_SPECS (default: the repository's task_specs/).
"""
import os

# MuJoCo picks its GL backend at import time: offscreen EGL unless the caller chose otherwise.
os.environ.setdefault("MUJOCO_GL", "egl")
if os.environ["MUJOCO_GL"] == "egl":
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from .factory import (INVALID_GROUP, TASK_SPECS_ENV, build_definitions, load_task_folder,  # noqa: E402
                      task_specs_dir)
from .resources import RunsResource  # noqa: E402

defs = build_definitions()

__all__ = ["defs", "build_definitions", "load_task_folder", "task_specs_dir", "RunsResource",
           "INVALID_GROUP", "TASK_SPECS_ENV"]
