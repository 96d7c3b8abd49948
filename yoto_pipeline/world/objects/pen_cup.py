"""A pen and a pen cup (the `reorient pen` task of the paper's appendix).

pen (length x diameter, cm): a rigid cylinder lying on the table along the body's x, its axis at
diameter/2. Its geom has condim 6, so rolling friction keeps it from rolling away by itself.
cup (height x diameter, cm): an open cylinder (the mug's ring wall, wall_m thick, on a disc
floor) that pens are dropped into.
"""
from __future__ import annotations

import math

from . import ObjectBuildError
from .base import ObjectContext, ObjectXml
from .lidded_box import Part, parts_xml
from .mug import cylinder_container, open_cylinder_parts

# a cylinder's z axis turned onto the body's x axis (90 degrees about y)
ALONG_X = (math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0)


def build_pen(ctx: ObjectContext) -> ObjectXml:
    length, diameter = (float(v) for v in ctx.size_m)
    where = f"object {ctx.name!r} (pen, instance {ctx.instance.category!r})"
    if diameter < 0.004 or diameter > 0.03 or length < 5 * diameter:
        raise ObjectBuildError(f"{where}: size {ctx.instance.size_cm} cm is not a pen; diameter must lie in "
                               f"[0.4, 3] cm and length be at least 5 diameters")
    shaft = Part(f"{ctx.name}/geom", "cylinder", (0.0, 0.0, diameter / 2), (diameter / 2, length / 2), ALONG_X,
                 extra='condim="6"')
    body = "\n".join([
        ctx.root_open(free=True),
        parts_xml([shaft], ctx.instance.mass_kg, ctx.rgba),
        ctx.site("body"),
        "</body>",
    ])
    return ObjectXml(body)


def build_cup(ctx: ObjectContext) -> ObjectXml:
    height, diameter = (float(v) for v in ctx.size_m)
    wall = ctx.param("wall_m")
    where = f"object {ctx.name!r} (cup, instance {ctx.instance.category!r})"
    if not 0.002 <= wall <= 0.012:
        raise ObjectBuildError(f"{where}: wall_m {wall} must lie in [0.002, 0.012]")
    if height < 0.04 or diameter < 0.03:
        raise ObjectBuildError(f"{where}: size {ctx.instance.size_cm} cm is too small; a cup needs height "
                               f">= 4 cm and diameter >= 3 cm")
    parts = open_cylinder_parts(f"{ctx.name}/", height, diameter, wall)
    body = "\n".join([
        ctx.root_open(free=True),
        parts_xml(parts, ctx.instance.mass_kg, ctx.rgba),
        ctx.site("body"),
        ctx.site("mouth", (0.0, 0.0, height)),
        "</body>",
    ])
    return ObjectXml(body, container=cylinder_container(ctx.name, height, diameter, wall))


BUILDERS = {"pen": build_pen, "cup": build_cup}
