"""Rigid primitives: a cuboid (L x W x H) and an upright cylinder (H x D), free on the table."""
from __future__ import annotations

from .base import ObjectContext, ObjectXml


def _inertia_box(m: float, l: float, w: float, h: float) -> str:
    return f"{m * (w * w + h * h) / 12:.6g} {m * (l * l + h * h) / 12:.6g} {m * (l * l + w * w) / 12:.6g}"


def build_box(ctx: ObjectContext) -> ObjectXml:
    l, w, h = ctx.size_m
    body = "\n".join([
        ctx.root_open(free=True),
        f'<inertial pos="0 0 {h / 2:.6g}" mass="{ctx.instance.mass_kg}" diaginertia="{_inertia_box(ctx.instance.mass_kg, l, w, h)}"/>',
        f'<geom name="{ctx.name}/geom" type="box" pos="0 0 {h / 2:.6g}" size="{l / 2:.6g} {w / 2:.6g} {h / 2:.6g}" '
        f'rgba="{ctx.rgba}" class="object"/>',
        ctx.site("body"),
        "</body>",
    ])
    return ObjectXml(body)


def build_cylinder(ctx: ObjectContext) -> ObjectXml:
    h, d = ctx.size_m
    m, r = ctx.instance.mass_kg, d / 2
    ixx = m * (3 * r * r + h * h) / 12
    body = "\n".join([
        ctx.root_open(free=True),
        f'<inertial pos="0 0 {h / 2:.6g}" mass="{m}" diaginertia="{ixx:.6g} {ixx:.6g} {m * r * r / 2:.6g}"/>',
        f'<geom name="{ctx.name}/geom" type="cylinder" pos="0 0 {h / 2:.6g}" size="{r:.6g} {h / 2:.6g}" '
        f'rgba="{ctx.rgba}" class="object"/>',
        ctx.site("body"),
        "</body>",
    ])
    return ObjectXml(body)


BUILDERS = {"box": build_box, "cylinder": build_cylinder}
