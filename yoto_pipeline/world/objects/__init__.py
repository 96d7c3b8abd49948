"""Object builders: one module per family of kinds, each exporting BUILDERS = {kind: build_fn}.

A build function takes an ObjectContext and returns ObjectXml. It must create the root body
named after the object, a site "<object>/<frame>" for every frame of its kind in spec.kinds.KINDS,
and a joint "<object>/<joint>" for every joint listed there.
"""
from __future__ import annotations

import importlib
from typing import Callable

from .base import ObjectContext, ObjectXml

KIND_MODULES = {
    "box": "primitives", "cylinder": "primitives",
    "drawer": "drawer",
    "capped_bottle": "bottles", "water_bottle": "bottles",
    "mug": "mug",
    "lidded_box": "lidded_box",
    "flap_box": "flap_box",
    "pen": "pen_cup", "cup": "pen_cup",
    "basket": "basket",
}


class ObjectBuildError(ValueError):
    pass


def builder_for(kind: str) -> Callable[[ObjectContext], ObjectXml]:
    if kind not in KIND_MODULES:
        raise ObjectBuildError(f"no builder for object kind {kind!r}")
    module = importlib.import_module(f"{__name__}.{KIND_MODULES[kind]}")
    try:
        return module.BUILDERS[kind]
    except (AttributeError, KeyError) as exc:
        raise ObjectBuildError(f"module {module.__name__} does not build kind {kind!r}") from exc


__all__ = ["ObjectContext", "ObjectXml", "ObjectBuildError", "builder_for", "KIND_MODULES"]
