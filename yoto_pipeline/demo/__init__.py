"""Demonstrations: the synthetic human-hands renderer and ingestion of recorded binocular videos."""
