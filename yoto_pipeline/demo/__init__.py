"""Demonstrations: the synthetic human-hands renderer and ingestion of recorded binocular videos.

Public API (imported lazily, so that `from yoto_pipeline.demo import glove` stays light):
    make_raw_video(task, out_dir)           the raw_video asset: recorded if the YAML names one, else synthetic
    render_synthetic_demo(task, out_dir)    render the teaching with two gloved hands
    ingest_recorded(task, out_dir=None)     validate (and copy) a recorded demonstration
    load_raw_video(folder) -> RawVideo      validate and open a raw_video folder
    DemoError                               the layer's one exception type
"""
from __future__ import annotations

from importlib import import_module

_EXPORTS = {
    "DemoError": "errors",
    "RawVideo": "ingest", "load_raw_video": "ingest", "ingest_recorded": "ingest", "load_calibration": "ingest",
    "render_synthetic_demo": "synthetic", "make_raw_video": "synthetic", "DemoSimulation": "synthetic",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(import_module(f"{__name__}.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
