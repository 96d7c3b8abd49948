"""yoto_pipeline: the library behind the YOTO bimanual pipeline. It never imports Dagster."""

__version__ = "0.1.0"
