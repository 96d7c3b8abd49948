"""A delivery box (L x W x H, the closed box) with four hinged, spring-loaded flaps.

Cardboard of BOARD_M thickness: a floor, two long walls (along x, up to H - BOARD_M) and two short
walls (along y, up to H - 2 BOARD_M), all on a free root body. The short flaps
"<obj>/flap_short_a" (hinged on the +x edge) and "_b" (-x edge) lie closed on the short walls;
the long flaps "<obj>/flap_long_a" (+y edge) and "_b" (-y edge) lie closed on top of them, so a
short flap opens only once the long flaps are out of its way. Every flap hinges about the top
outer edge of its closed plate; joint value 0 = closed (horizontal, covering the top), positive
opens, up to 269 deg where the flap hangs flush against the box's outer wall. Between the long
flaps' free edges lies a gap of W - 2 long_flap, and between the short flaps' free edges
L - 2 short_flap, through which a gripper reaches below a free edge and flicks the flap up.

Flicking: closed fingers pointing down, dipped 1-2 cm below the free edge in the gap, pressed
against the edge by under a board thickness and moved along the edge's arc about the hinge lift
the flap by friction (tests/test_objects_physical.py::_flick). A slide toward the hinge at
constant height does not: the contact force on the edge is horizontal, friction (mu = 1) holds
the edge down, and the box tips instead.

The spring of each flap is a zero-length spatial tendon between an anchor on the box and a point
on the flap, both near the hinge: its torque is -S sin(theta + beta), an over-centre (toggle)
spring. S and beta are set per flap so that the closed-position stiffness is spring_nm_per_rad
and the flap's net torque (spring + gravity) changes sign at overcentre_deg: flicked open less
than that, the flap falls back closed; pushed beyond, it swings on and rests against the wall.

MuJoCo filters contacts between a body and its parent, so the flaps never touch the walls: the
joint range [0, 269 deg] stands for the wall tops (closed) and the outer wall (open). Flaps do
touch each other (a closed long flap holds a short flap down). The instance mass is spread over
the board area (floor, walls, flaps) at one areal density.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from .base import ObjectContext, ObjectXml

BOARD_M = 0.004            # corrugated cardboard
CLEARANCE_M = 0.001        # flap edges to walls, long flaps above short flaps (0.5 mm)
OPEN_LIMIT_DEG = 269.0     # the flap hangs against the outer wall
ANCHOR_M = 0.02            # spring anchor and flap attachment distances from the hinge
GRAVITY = 9.81


def _err(ctx: ObjectContext, message: str):
    from . import ObjectBuildError
    return ObjectBuildError(f"object {ctx.name!r} (flap_box, instance {ctx.instance.category!r}): {message}")


def _f(*values: float) -> str:
    return " ".join(f"{float(v):.9g}" for v in values)


def _quat_from_columns(x, y, z) -> str:
    qx, qy, qz, qw = Rotation.from_matrix(np.column_stack([x, y, z])).as_quat()
    return _f(qw, qx, qy, qz)


def net_torque(theta: np.ndarray, spring: float, beta: float, gravity: float) -> np.ndarray:
    """Spring + gravity torque about a flap's hinge (positive opens) at opening angles theta (rad)."""
    return -spring * np.sin(theta + beta) - gravity * np.cos(theta)


def solve_spring(stiffness: float, overcentre: float, gravity: float) -> tuple[float, float]:
    """(S, beta) of the toggle spring -S sin(theta + beta) with closed-position stiffness
    S cos(beta) = stiffness whose net torque with gravity G cos(theta) is zero at overcentre;
    raises ValueError when no such spring keeps the flap closed below and open above it."""
    def residual(beta: float) -> float:
        return float(net_torque(np.array([overcentre]), stiffness / math.cos(beta), beta, gravity)[0])

    betas = np.radians(np.linspace(-80, 80, 321))
    values = np.array([residual(b) for b in betas])
    roots = []
    for i in np.flatnonzero(np.sign(values[:-1]) != np.sign(values[1:])):
        lo, hi = betas[i], betas[i + 1]
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if np.sign(residual(mid)) == np.sign(residual(lo)):
                lo = mid
            else:
                hi = mid
        roots.append(0.5 * (lo + hi))
    limit = math.radians(OPEN_LIMIT_DEG)
    below = np.linspace(0.0, overcentre - math.radians(3), 200)
    above = np.linspace(overcentre + math.radians(3), limit, 200)
    for beta in roots:
        spring = stiffness / math.cos(beta)
        if (net_torque(below, spring, beta, gravity) < 0).all() and (net_torque(above, spring, beta, gravity) > 0).all():
            return spring, beta
    raise ValueError(f"no toggle spring of stiffness {stiffness} N m/rad against a flap weight torque of "
                     f"{gravity:.4f} N m turns over at {math.degrees(overcentre):.0f} deg")


def build_flap_box(ctx: ObjectContext) -> ObjectXml:
    n = ctx.name
    L, W, H = ctx.size_m
    t = BOARD_M
    long_l, short_l = ctx.param("long_flap_cm") / 100, ctx.param("short_flap_cm") / 100
    stiffness, damping = ctx.param("spring_nm_per_rad"), ctx.param("hinge_damping")
    overcentre = math.radians(ctx.param("overcentre_deg"))
    if 2 * long_l + 2 * CLEARANCE_M > W:
        raise _err(ctx, f"two long flaps of {long_l * 100:g} cm overlap across the width {W * 100:g} cm")
    if 2 * short_l + 2 * CLEARANCE_M > L:
        raise _err(ctx, f"two short flaps of {short_l * 100:g} cm overlap across the length {L * 100:g} cm")
    if min(long_l, short_l) < 2 * ANCHOR_M or H < 4 * t or min(L, W) < 8 * t:
        raise _err(ctx, f"sizes {L * 100:g} x {W * 100:g} x {H * 100:g} cm with flaps {long_l * 100:g} / "
                        f"{short_l * 100:g} cm are too small for a {t * 1000:g} mm cardboard box")
    if stiffness <= 0 or damping < 0 or not math.radians(95) < overcentre < math.radians(OPEN_LIMIT_DEG - 20):
        raise _err(ctx, f"spring_nm_per_rad ({stiffness}) must be > 0, hinge_damping ({damping}) >= 0 and "
                        f"overcentre_deg ({math.degrees(overcentre):g}) within 95..{OPEN_LIMIT_DEG - 20:g}")

    # parts: (name, centre, half sizes) in the root frame, flaps separately
    h_long, h_short = H - t, H - 2 * t
    walls = [
        ("floor", (0, 0, t / 2), (L / 2, W / 2, t / 2)),
        ("wall_long_a", (0, W / 2 - t / 2, (t + h_long) / 2), (L / 2, t / 2, (h_long - t) / 2)),
        ("wall_long_b", (0, -W / 2 + t / 2, (t + h_long) / 2), (L / 2, t / 2, (h_long - t) / 2)),
        ("wall_short_a", (L / 2 - t / 2, 0, (t + h_short) / 2), (t / 2, W / 2 - t, (h_short - t) / 2)),
        ("wall_short_b", (-L / 2 + t / 2, 0, (t + h_short) / 2), (t / 2, W / 2 - t, (h_short - t) / 2)),
    ]
    # flaps: name, hinge point, opening axis, inward direction, depth, span along the hinge, plate thickness
    ex, ey, ez = np.eye(3)
    flaps = [
        ("flap_long_a", (0, W / 2, H), -ex, -ey, long_l, L - 2 * CLEARANCE_M, t - CLEARANCE_M / 2),
        ("flap_long_b", (0, -W / 2, H), ex, ey, long_l, L - 2 * CLEARANCE_M, t - CLEARANCE_M / 2),
        ("flap_short_a", (L / 2, 0, H - t), ey, -ex, short_l, W - 2 * t - 2 * CLEARANCE_M, t),
        ("flap_short_b", (-L / 2, 0, H - t), -ey, ex, short_l, W - 2 * t - 2 * CLEARANCE_M, t),
    ]
    area = sum(4 * hs[0] * hs[1] if name == "floor" else 4 * max(hs[0], hs[1]) * hs[2] for name, _, hs in walls)
    area += sum(depth * span for *_, depth, span, _ in flaps)
    density = ctx.instance.mass_kg / area  # kg per m^2 of board

    lines = [ctx.root_open(free=True)]
    for name, centre, hs in walls:
        face = 4 * hs[0] * hs[1] if name == "floor" else 4 * max(hs[0], hs[1]) * hs[2]
        lines.append(f'<geom name="{n}/{name}" type="box" pos="{_f(*centre)}" size="{_f(*hs)}" '
                     f'mass="{density * face:.9g}" rgba="{ctx.rgba}" class="object"/>')
    lines.append(ctx.site("body"))

    tendons, anchors = [], []
    flap_xml = []
    for name, hinge, axis, inward, depth, span, thick in flaps:
        mass = density * depth * span
        gravity = mass * GRAVITY * depth / 2
        try:
            spring, beta = solve_spring(stiffness, overcentre, gravity)
        except ValueError as exc:
            raise _err(ctx, f"{name}: {exc}") from None
        alpha = -beta  # anchor direction in the flap's rotation plane, from inward toward up
        anchor = np.asarray(hinge) + ANCHOR_M * (math.cos(alpha) * inward + math.sin(alpha) * ez)
        anchors.append(f'<site name="{n}/{name}_anchor" pos="{_f(*anchor)}" size="0.002" rgba="0 0 0 0" group="3"/>')
        flap_xml += [
            f'<body name="{n}/{name}" pos="{_f(*hinge)}" quat="{_quat_from_columns(axis, inward, ez)}">',
            f'<joint name="{n}/{name}" type="hinge" axis="1 0 0" range="0 {math.radians(OPEN_LIMIT_DEG):.9g}" '
            f'limited="true" damping="{damping:.9g}" armature="0.0001"/>',
            f'<geom name="{n}/{name}_plate" type="box" pos="{_f(0, depth / 2, -thick / 2)}" '
            f'size="{_f(span / 2, depth / 2, thick / 2)}" mass="{mass:.9g}" rgba="{ctx.rgba}" class="object"/>',
            ctx.site(name, (0, depth, -thick / 2)),
            f'<site name="{n}/{name}_spring" pos="{_f(0, ANCHOR_M, 0)}" size="0.002" rgba="0 0 0 0" group="3"/>',
            "</body>",
        ]
        tendons.append(
            f'<spatial name="{n}/{name}_spring" stiffness="{spring / ANCHOR_M ** 2:.9g}" springlength="0" '
            f'width="0.001" rgba="0 0 0 0" group="3">'
            f'<site site="{n}/{name}_anchor"/><site site="{n}/{name}_spring"/></spatial>')
    lines += anchors + flap_xml + ["</body>"]
    return ObjectXml(body="\n".join(lines), tendons="".join(tendons))


BUILDERS = {"flap_box": build_flap_box}
