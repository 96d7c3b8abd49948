"""The policy layer's one exception type."""
from __future__ import annotations


class PolicyError(RuntimeError):
    """A policy that cannot be configured, trained, saved, loaded or queried; the message says where
    (config field, checkpoint path, input shape)."""
