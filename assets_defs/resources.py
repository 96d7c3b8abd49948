"""Dagster resources: where run outputs go."""
from __future__ import annotations

import dagster as dg

from yoto_pipeline.artifacts import RunLayout, runs_root


class RunsResource(dg.ConfigurableResource):
    """Root of the run outputs: `root` if set, else $YOTO_RUNS, else ./runs (read when a run starts)."""

    root: str = ""

    def layout(self, task: str) -> RunLayout:
        return RunLayout.for_task(task, self.root or None)

    @property
    def path(self) -> str:
        return str(runs_root(self.root or None))
