import os

# Offscreen rendering must be chosen before mujoco is first imported by any test module.
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
