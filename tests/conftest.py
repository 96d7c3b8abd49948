import os

# Offscreen rendering must be chosen before mujoco is first imported by any test module.
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")


from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

WORKCELL = Path(__file__).resolve().parents[1] / "task_specs" / "workcell.yaml"


@pytest.fixture(scope="session")
def cell():
    """The shared workcell (task_specs/workcell.yaml)."""
    from yoto_pipeline.spec import load_workcell
    return load_workcell(WORKCELL)


@pytest.fixture(scope="session")
def solvers(cell):
    """Both arms' IK solvers on the shared workcell (a module may override with its own scene's)."""
    from yoto_pipeline.motion import arm_solvers
    return arm_solvers(cell)
