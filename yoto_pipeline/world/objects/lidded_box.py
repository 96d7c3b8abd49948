"""A box with a loose lid (the paper's `uncover lid` task), plus the small MJCF part helpers the
container builders share (drawer, basket, mug, cup).

lidded_box (length x width x height of the CLOSED box, cm): an open-top body (floor and four
walls) and a separate free body, the lid: a top plate with a skirt of lid_height_cm that hangs
over the body's walls with clearance_m on each side. The lid rests on the walls' top edges. Two
grippers lift it from two opposite sides: squeezing the skirt's lower part, or hooking their
fingertips under the skirt's lower edge, which stands out WALL_M + clearance_m beyond the body's
wall. Nothing holds the lid but gravity and friction.

Frames (axes as the body's: x along the length, y across, z up): "lid" at the lid's centre (half
lid_height_cm below its top); "skirt_py" / "skirt_ny" on the lid, at the middle of the lower edge
of its long skirts' outer faces (y = +-width/2, lid_height_cm below the top); "foot_py" /
"foot_ny" on the box body, on the table right below them. A grasp taught relative to the skirt
frames holds every instance the same way (whatever its width and lid height), and a set-down
taught relative to the foot frames puts the lid's edge at the same height above the table
(whatever the box's height).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import ObjectBuildError
from .base import ContainerSpec, ObjectContext, ObjectXml

# Wall and plate thickness of the box body and of the lid (m): stiff cardboard / thin wood.
WALL_M = 0.006


def fmt(values) -> str:
    return " ".join(f"{float(v):.6g}" for v in values)


@dataclass(frozen=True)
class Part:
    """One collision geom of a body; its mass share is proportional to its volume."""
    name: str
    type: str  # box | cylinder | capsule | sphere
    pos: tuple[float, float, float]
    size: tuple[float, ...]
    quat: tuple[float, float, float, float] | None = None
    extra: str = ""

    @property
    def volume(self) -> float:
        s = self.size
        if self.type == "box":
            return 8.0 * s[0] * s[1] * s[2]
        if self.type == "cylinder":
            return np.pi * s[0] ** 2 * 2 * s[1]
        if self.type == "capsule":
            return np.pi * s[0] ** 2 * 2 * s[1] + 4.0 / 3.0 * np.pi * s[0] ** 3
        if self.type == "sphere":
            return 4.0 / 3.0 * np.pi * s[0] ** 3
        raise ObjectBuildError(f"part {self.name!r}: unsupported geom type {self.type!r}")


def box_part(name: str, lo, hi, extra: str = "") -> Part:
    """An axis-aligned box between two corners (body frame)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    if np.any(hi <= lo):
        raise ObjectBuildError(f"part {name!r}: corners {lo.tolist()} .. {hi.tolist()} do not span a box")
    return Part(name, "box", tuple((lo + hi) / 2), tuple((hi - lo) / 2), extra=extra)


def parts_xml(parts: list[Part], mass: float, rgba: str, geom_class: str = "object") -> str:
    """The geoms of one body carrying `mass` in total, shared by volume (MuJoCo derives the
    body's centre of mass and inertia from them)."""
    total = sum(p.volume for p in parts)
    lines = []
    for p in parts:
        quat = f' quat="{fmt(p.quat)}"' if p.quat is not None else ""
        lines.append(f'<geom name="{p.name}" type="{p.type}" pos="{fmt(p.pos)}" size="{fmt(p.size)}"{quat} '
                     f'mass="{mass * p.volume / total:.6g}" rgba="{rgba}" class="{geom_class}" {p.extra}/>')
    return "\n".join(lines)


def open_box_parts(prefix: str, length: float, width: float, height: float, wall: float,
                   z0: float = 0.0, floor: float | None = None) -> list[Part]:
    """Floor and four walls of an open-top box of outer size length x width x height whose floor's
    underside is at z0 (body frame, centred in x and y). The long walls (+-y) run the full length;
    the short walls (+-x) fit between them."""
    floor = wall if floor is None else floor
    hx, hy, top = length / 2, width / 2, z0 + height
    return [
        box_part(f"{prefix}floor", (-hx, -hy, z0), (hx, hy, z0 + floor)),
        box_part(f"{prefix}wall_py", (-hx, hy - wall, z0 + floor), (hx, hy, top)),
        box_part(f"{prefix}wall_ny", (-hx, -hy, z0 + floor), (hx, -hy + wall, top)),
        box_part(f"{prefix}wall_px", (hx - wall, -hy + wall, z0 + floor), (hx, hy - wall, top)),
        box_part(f"{prefix}wall_nx", (-hx, -hy + wall, z0 + floor), (-hx + wall, hy - wall, top)),
    ]


def placed_pose(ctx: ObjectContext, local_pos) -> tuple[str, str]:
    """World pos and quat (MJCF strings) of a point of the object's body frame, for an extra
    top-level body (e.g. a loose lid) that starts attached to the object."""
    yaw = np.radians(ctx.pose.yaw_deg)
    c, s = np.cos(yaw), np.sin(yaw)
    x, y, z = local_pos
    world = (ctx.pose.xy[0] + c * x - s * y, ctx.pose.xy[1] + s * x + c * y, z)
    return fmt(world), f"{np.cos(yaw / 2):.12g} 0 0 {np.sin(yaw / 2):.12g}"


class LiddedBoxGeometry:
    """The numbers of one lidded-box instance (m), checked for a physically sensible shape."""

    def __init__(self, ctx: ObjectContext):
        self.length, self.width, self.height = (float(v) for v in ctx.size_m)
        self.lid_h = ctx.param("lid_height_cm") / 100.0
        self.clearance = ctx.param("clearance_m")
        self.lid_mass = ctx.param("lid_mass_kg")
        self.body_mass = ctx.instance.mass_kg - self.lid_mass
        inset = WALL_M + self.clearance
        self.body_length = self.length - 2 * inset
        self.body_width = self.width - 2 * inset
        self.body_height = self.height - WALL_M  # the lid's top plate rests on the walls
        where = f"object {ctx.name!r} (lidded_box, instance {ctx.instance.category!r})"
        if self.body_mass <= 0:
            raise ObjectBuildError(f"{where}: mass_kg {ctx.instance.mass_kg} must exceed lid_mass_kg {self.lid_mass} "
                             f"(mass_kg is the closed box with its lid)")
        if self.clearance <= 0 or self.clearance > 0.01:
            raise ObjectBuildError(f"{where}: clearance_m {self.clearance} must lie in (0, 0.01]")
        if self.lid_h < WALL_M + 0.01:
            raise ObjectBuildError(f"{where}: lid_height_cm {self.lid_h * 100:g} leaves no skirt to hold; "
                             f"it must be at least {(WALL_M + 0.01) * 100:g} cm")
        if self.lid_h > self.height - 0.02:
            raise ObjectBuildError(f"{where}: lid_height_cm {self.lid_h * 100:g} must stay 2 cm below the box "
                             f"height {self.height * 100:g} cm")
        if min(self.body_length, self.body_width) < 0.03:
            raise ObjectBuildError(f"{where}: size {ctx.instance.size_cm} cm is too small for walls of "
                             f"{WALL_M * 100:g} cm and the lid's clearance")


def build_lidded_box(ctx: ObjectContext) -> ObjectXml:
    g = LiddedBoxGeometry(ctx)
    n = ctx.name
    body_parts = open_box_parts(f"{n}/", g.body_length, g.body_width, g.body_height, WALL_M)
    # Lid in its own frame: origin at the lid's centre (the "lid" site), z up.
    hx, hy, hz = g.length / 2, g.width / 2, g.lid_h / 2
    skirt_top = hz - WALL_M
    lid_parts = [
        box_part(f"{n}/lid_top", (-hx, -hy, skirt_top), (hx, hy, hz)),
        box_part(f"{n}/lid_skirt_py", (-hx, hy - WALL_M, -hz), (hx, hy, skirt_top)),
        box_part(f"{n}/lid_skirt_ny", (-hx, -hy, -hz), (hx, -hy + WALL_M, skirt_top)),
        box_part(f"{n}/lid_skirt_px", (hx - WALL_M, -hy + WALL_M, -hz), (hx, hy - WALL_M, skirt_top)),
        box_part(f"{n}/lid_skirt_nx", (-hx, -hy + WALL_M, -hz), (-hx + WALL_M, hy - WALL_M, skirt_top)),
    ]
    lid_pos, lid_quat = placed_pose(ctx, (0.0, 0.0, g.height - hz))
    r, gr, b = ctx.instance.color
    lid_rgba = f"{min(1.0, r * 1.15 + 0.05):.4g} {min(1.0, gr * 1.15 + 0.05):.4g} {min(1.0, b * 1.15 + 0.05):.4g} 1"
    body = "\n".join([
        ctx.root_open(free=True),
        parts_xml(body_parts, g.body_mass, ctx.rgba),
        ctx.site("body"),
        ctx.site("foot_py", (0.0, hy, 0.0)),
        ctx.site("foot_ny", (0.0, -hy, 0.0)),
        "</body>",
        f'<body name="{n}/lid" pos="{lid_pos}" quat="{lid_quat}">',
        f'<freejoint name="{n}/lid_free"/>',
        parts_xml(lid_parts, g.lid_mass, lid_rgba),
        f'<site name="{n}/lid" pos="0 0 0" size="0.004" rgba="0 1 0 0"/>',
        *(f'<site name="{n}/skirt_{tag}" pos="0 {s * hy:.6g} {-hz:.6g}" size="0.004" rgba="0 1 0 0"/>'
          for tag, s in (("py", 1), ("ny", -1))),
        "</body>",
    ])
    inner = ContainerSpec(body=n, shape="box", floor=(0.0, 0.0, WALL_M), height=g.body_height - WALL_M,
                          half_xy=(g.body_length / 2 - WALL_M, g.body_width / 2 - WALL_M))
    return ObjectXml(body, container=inner)


BUILDERS = {"lidded_box": build_lidded_box}
