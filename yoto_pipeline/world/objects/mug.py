"""A mug (the paper's `pour water` task) and the open-cylinder wall the pen cup shares.

mug (height x diameter, cm): an open cylinder whose wall is a closed ring of overlapping boxes of
wall_m thickness on a disc floor, and a side handle on the body's +x: two horizontal arms from the
wall and a vertical outer bar, handle_size_cm out from the wall. The bar (HANDLE_BAR_DY thick across,
HANDLE_BAR_DX deep) is what a parallel gripper pinches, jaws opening along y, approaching along -x;
the gap behind the bar takes the fingertips. The wall boxes stop WALL_LIFT above the floor's
underside, so the mug stands on its floor disc alone. Particles of radius >= 5 mm cannot pass the
ring: neighbouring boxes overlap on the outside and leave no gap on the inside.
"""
from __future__ import annotations

import math


from . import ObjectBuildError
from .base import ContainerSpec, ObjectContext, ObjectXml
from .lidded_box import Part, box_part, parts_xml

HANDLE_BAR_DX = 0.012   # outer bar depth, radial (m)
HANDLE_BAR_DY = 0.02    # outer bar thickness, tangential: what the jaws pinch (m)
HANDLE_ARM_DZ = 0.012   # thickness of the two arms joining the bar to the wall (m)
FLOOR_M = 0.006         # floor thickness (m)
WALL_LIFT = 0.001       # wall boxes end this far above the floor's underside (m)
SEGMENT_TARGET_M = 0.012  # about this much wall circumference per box


def ring_parts(prefix: str, radius: float, wall: float, z0: float, z1: float,
               segments: int | None = None) -> list[Part]:
    """A closed cylindrical wall of outer `radius` and thickness `wall` from z0 to z1, as boxes
    whose outer faces are tangent to the circle and long enough to close the polygon."""
    n = segments or max(16, int(math.ceil(2 * math.pi * radius / SEGMENT_TARGET_M)))
    half_len = radius * math.tan(math.pi / n) * 1.05
    rc = radius - wall / 2
    parts = []
    for i in range(n):
        a = 2 * math.pi * i / n
        quat = (math.cos(a / 2), 0.0, 0.0, math.sin(a / 2))
        parts.append(Part(f"{prefix}wall{i}", "box", (rc * math.cos(a), rc * math.sin(a), (z0 + z1) / 2),
                          (wall / 2, half_len, (z1 - z0) / 2), quat))
    return parts


def open_cylinder_parts(prefix: str, height: float, diameter: float, wall: float) -> list[Part]:
    radius = diameter / 2
    floor = Part(f"{prefix}floor", "cylinder", (0.0, 0.0, FLOOR_M / 2), (radius - wall / 2, FLOOR_M / 2))
    return [floor] + ring_parts(prefix, radius, wall, WALL_LIFT, height)


def cylinder_container(body: str, height: float, diameter: float, wall: float) -> ContainerSpec:
    return ContainerSpec(body=body, shape="cylinder", floor=(0.0, 0.0, FLOOR_M), height=height - FLOOR_M,
                         radius=diameter / 2 - wall)


class MugGeometry:
    def __init__(self, ctx: ObjectContext):
        self.height, self.diameter = (float(v) for v in ctx.size_m)
        self.wall = ctx.param("wall_m")
        self.handle_size = ctx.param("handle_size_cm") / 100.0
        where = f"object {ctx.name!r} (mug, instance {ctx.instance.category!r})"
        if not 0.002 <= self.wall <= 0.012:
            raise ObjectBuildError(f"{where}: wall_m {self.wall} must lie in [0.002, 0.012]")
        if self.height < 0.07 or self.diameter < 0.04:
            raise ObjectBuildError(f"{where}: size {ctx.instance.size_cm} cm is too small; a mug needs height "
                                   f">= 7 cm (room for the fingers inside its handle) and diameter >= 4 cm")
        if not 0.03 <= self.handle_size <= 0.08:
            raise ObjectBuildError(f"{where}: handle_size_cm {self.handle_size * 100:g} must lie in [3, 8] so the "
                                   f"fingertips fit behind the bar")
        radius = self.diameter / 2
        self.radius = radius
        self.handle_z0 = max(0.15 * self.height, FLOOR_M + 0.005)
        self.handle_z1 = 0.9 * self.height
        self.bar_x1 = radius + self.handle_size
        self.bar_x0 = self.bar_x1 - HANDLE_BAR_DX
        self.handle_z = (self.handle_z0 + self.handle_z1) / 2


def build_mug(ctx: ObjectContext) -> ObjectXml:
    g = MugGeometry(ctx)
    n = ctx.name
    arm_in = g.radius - g.wall / 2  # arms start inside the wall so they fuse with it
    ty = HANDLE_BAR_DY / 2
    parts = open_cylinder_parts(f"{n}/", g.height, g.diameter, g.wall) + [
        box_part(f"{n}/handle_arm_low", (arm_in, -ty, g.handle_z0), (g.bar_x0, ty, g.handle_z0 + HANDLE_ARM_DZ)),
        box_part(f"{n}/handle_arm_high", (arm_in, -ty, g.handle_z1 - HANDLE_ARM_DZ), (g.bar_x0, ty, g.handle_z1)),
        box_part(f"{n}/handle", (g.bar_x0, -ty, g.handle_z0), (g.bar_x1, ty, g.handle_z1)),
    ]
    body = "\n".join([
        ctx.root_open(free=True),
        parts_xml(parts, ctx.instance.mass_kg, ctx.rgba),
        ctx.site("body"),
        ctx.site("handle", ((g.bar_x0 + g.bar_x1) / 2, 0.0, g.handle_z)),
        ctx.site("mouth", (0.0, 0.0, g.height)),
        "</body>",
    ])
    return ObjectXml(body, container=cylinder_container(n, g.height, g.diameter, g.wall))


BUILDERS = {"mug": build_mug}
