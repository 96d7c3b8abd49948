"""Dagster resources: where run outputs go."""
from __future__ import annotations

import dagster as dg

from yoto_pipeline.artifacts import RunLayout, runs_root
from yoto_pipeline.dataset.remote import datasets_url


class RunsResource(dg.ConfigurableResource):
    """Root of the run outputs: `root` if set, else $YOTO_RUNS, else ./runs (read when a run starts).
    Training datasets are also published under `datasets_url` (else $YOTO_DATASETS_URL), an fsspec URL
    such as s3://bucket/yoto, and training reads them from there; empty: they stay in the run folder."""

    root: str = ""
    datasets_url: str = ""

    def layout(self, task: str) -> RunLayout:
        return RunLayout.for_task(task, self.root or None)

    @property
    def datasets(self) -> str:
        return datasets_url(self.datasets_url or None)

    @property
    def path(self) -> str:
        return str(runs_root(self.root or None))
