"""Bottles: a capped bottle whose cap unscrews by friction, and a capless bottle full of water.

capped_bottle (H x D, H = height of the closed bottle to the cap top)
    The bottle is a free body: a main cylinder, a convex frustum shoulder and a neck whose top
    stops CAP_GAP_M below the cap. The cap is its own free body ("<obj>/cap", free joint
    "<obj>/cap_free"), so that once unscrewed it can be carried away and put down anywhere.
    While threaded it is welded (equality "<obj>/cap_hold") to a geometry-less seat body that rides
    the thread on the bottle: a z-hinge "<obj>/cap_turn" (armature, frictionloss = the cap's
    friction torque) and a z-slide "<obj>/cap_rise" tied to it by the joint equality
    "<obj>/thread" (rise = thread_pitch_m per turn). Positive rotation about the bottle's +z
    (counter-clockwise seen from above) loosens; the hinge cannot turn tighter than closed. The
    runtime rule "<obj>/cap_release" switches both equalities off once cap_turn has reached
    free_after_turns turns (see world/runtime.py). The cap never overlaps the bottle, so bottle-cap
    contact stays on: a freed cap that is let go over the bottle lands on the neck.

water_bottle (H x D, H = height to the mouth rim)
    A hollow bottle: a floor disc, a wall of N_WALL flat plates, a conical shoulder of tilted
    plates and a neck of plates around the mouth (inner diameter mouth_diameter_cm). It holds
    `particles` loose spheres of radius particle_radius_m (condim 1, water density), bodies
    "<obj>/water_000" ..., stacked on a hexagonal lattice above the floor; they are frictionless
    (priority above every other geom, so all their contacts are condim 1). A frictionless sphere
    feels no torque, so each particle translates only: three world slides "<particle>/x|y|z"
    instead of a free joint (3 dofs, not 6: the Newton solver steps the 40-particle pour scene
    about twice as fast, with the same motion). The instance mass is
    the empty bottle's; the water adds its own. ObjectXml.container is the bottle's interior (a
    cylinder from the floor to the mouth), for particles_in predicates. The shoulder is a long
    22 deg cone and the mouth at least MIN_MOUTH_PARTICLES particle diameters wide, so that tilting
    the bottle 110 deg empties it (a flat shoulder or a narrow mouth traps or jams particles).
    Tuned with the workcell's Newton solver; with CG at 50 iterations a squeezed bottle's particles
    burst through its walls (100-200 iterations hold).
"""
from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from .base import ContainerSpec, ObjectContext, ObjectXml

CAP_GAP_M = 0.001            # neck top to cap bottom while threaded
CAPPED_SHOULDER_SLOPE = 2.5  # shoulder length per unit of radius change (neck radius = 0.7 cap radius)
CAP_SHELL_DENSITY = 250.0    # kg/m^3 of the cap's outer cylinder: a hollow plastic cap, ~4.5 g for 3.4x2 cm
CAP_TURN_ARMATURE = 0.01     # kg m^2; >= 0.01 (a low-inertia hinge with frictionloss creeps), and no more:
                             # its inertia reacts on the bottle when the wrist twists fast
CAP_RISE_FRICTION_N = 0.5    # with CAP_RISE_ARMATURE: keeps the seat still once the thread is released
CAP_RISE_ARMATURE = 0.01     # kg; stiffens the thread equality (its effective mass)
THREAD_EXTRA_TURNS = 1.0     # hinge/slide range beyond free_after_turns
SEAT_MASS_KG = 0.001         # the thread's geometry-less seat (counted in the bottle's mass)
# thread and cap weld: stiff (the minimum 2 timesteps), so the cap follows the seat within a degree
THREAD_SOLREF = "0.004 1"
# The cap is light (a few grams): MuJoCo's soft contacts scale with the lighter body's mass, so
# under a 30 N squeeze the workcell's pad contact (solref 0.01) lets the pads sink ~3 mm into it.
# The cap's own contact parameters win (priority above the pads'), stiff but the same friction.
CAP_CONTACT = 'priority="2" condim="4" friction="1 0.05 0.001" solref="0.004 1" solimp="0.95 0.99 0.001"'
STIFF_SOLIMP = "0.95 0.99 0.001"

WALL_M = 0.002               # water bottle wall plates
FLOOR_M = 0.003
N_WALL = 20                  # plates around the body
N_NECK = 12                  # plates around the neck
NECK_LENGTH_M = 0.015
SHOULDER_SLOPE = 2.5          # shoulder length per unit of radius change (a 22 deg cone): drains at 110 deg tilt
WATER_DENSITY = 1000.0
PARTICLE_GAP_M = 0.0006      # lattice spacing beyond touching
MIN_MOUTH_PARTICLES = 2.5    # mouth diameter in particle diameters: 2.6 poured 50/60 at 110 deg, 3.0 58/60, 3.2 60/60


def _err(ctx: ObjectContext, message: str):
    from . import ObjectBuildError
    return ObjectBuildError(f"object {ctx.name!r} ({ctx.obj.kind}, instance {ctx.instance.category!r}): {message}")


def _f(*values: float) -> str:
    return " ".join(f"{float(v):.9g}" for v in values)


def _quat(matrix: np.ndarray) -> str:
    x, y, z, w = Rotation.from_matrix(matrix).as_quat()
    return _f(w, x, y, z)


def _yaw_matrix(ctx: ObjectContext) -> np.ndarray:
    return Rotation.from_euler("z", ctx.pose.yaw_deg, degrees=True).as_matrix()


def _to_world(ctx: ObjectContext, local) -> np.ndarray:
    return _yaw_matrix(ctx) @ np.asarray(local, float) + np.array([ctx.pose.xy[0], ctx.pose.xy[1], 0.0])


def _world_body_open(ctx: ObjectContext, name: str, local_pos) -> str:
    """A top-level body at a point given in the object's (initial) body frame, same yaw."""
    yaw = math.radians(ctx.pose.yaw_deg)
    return (f'<body name="{name}" pos="{_f(*_to_world(ctx, local_pos))}" '
            f'quat="{_f(math.cos(yaw / 2), 0, 0, math.sin(yaw / 2))}">')


def _cylinder_inertia(m: float, r: float, h: float) -> str:
    ixx = m * (3 * r * r + h * h) / 12
    return _f(ixx, ixx, m * r * r / 2)


def cap_mass_kg(cap_diameter_m: float, cap_height_m: float) -> float:
    return CAP_SHELL_DENSITY * math.pi * (cap_diameter_m / 2) ** 2 * cap_height_m


# --------------------------------------------------------------------------- capped bottle

def build_capped_bottle(ctx: ObjectContext) -> ObjectXml:
    n = ctx.name
    h, d = ctx.size_m
    r = d / 2
    cap_h, cap_d = ctx.param("cap_height_cm") / 100, ctx.param("cap_diameter_cm") / 100
    cap_r = cap_d / 2
    pitch, turns = ctx.param("thread_pitch_m"), ctx.param("free_after_turns")
    friction = ctx.param("cap_friction_torque_nm")
    if cap_d >= d:
        raise _err(ctx, f"cap_diameter_cm {cap_d * 100:g} must be below the bottle diameter {d * 100:g}")
    if pitch <= 0 or turns <= 0 or friction < 0:
        raise _err(ctx, f"thread_pitch_m ({pitch}) and free_after_turns ({turns}) must be > 0, "
                        f"cap_friction_torque_nm ({friction}) >= 0")
    neck_r = 0.7 * cap_r
    neck_top = h - cap_h - CAP_GAP_M
    neck_len = min(NECK_LENGTH_M, 0.15 * h)
    shoulder_top = neck_top - neck_len
    shoulder_len = min((r - neck_r) * CAPPED_SHOULDER_SLOPE, 0.3 * h)
    body_top = shoulder_top - shoulder_len
    if body_top < 0.3 * h:
        raise _err(ctx, f"height {h * 100:g} cm leaves no bottle body below a {cap_h * 100:g} cm cap")
    m_cap = cap_mass_kg(cap_d, cap_h)
    m_bottle = ctx.instance.mass_kg - m_cap - SEAT_MASS_KG
    if m_bottle <= 0:
        raise _err(ctx, f"mass_kg {ctx.instance.mass_kg} must exceed the cap's own {m_cap:.4f} kg")

    ring = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    verts = [(rad * np.cos(a), rad * np.sin(a), z) for rad, z in ((r, body_top), (neck_r, shoulder_top)) for a in ring]
    assets = f'<mesh name="{n}/shoulder_mesh" vertex="{_f(*np.ravel(verts))}"/>'

    max_turn = 2 * np.pi * (turns + THREAD_EXTRA_TURNS)
    seat_z = h - cap_h
    body = "\n".join([
        ctx.root_open(free=True),
        f'<inertial pos="0 0 {neck_top / 2:.9g}" mass="{m_bottle:.9g}" '
        f'diaginertia="{_cylinder_inertia(m_bottle, r, neck_top)}"/>',
        f'<geom name="{n}/geom" type="cylinder" pos="0 0 {body_top / 2:.9g}" size="{r:.9g} {body_top / 2:.9g}" '
        f'rgba="{ctx.rgba}" class="object" mass="0"/>',
        f'<geom name="{n}/shoulder" type="mesh" mesh="{n}/shoulder_mesh" rgba="{ctx.rgba}" class="object" mass="0"/>',
        f'<geom name="{n}/neck" type="cylinder" pos="0 0 {(shoulder_top + neck_top) / 2:.9g}" '
        f'size="{neck_r:.9g} {neck_len / 2 + 1e-4:.9g}" rgba="{ctx.rgba}" class="object" mass="0"/>',
        ctx.site("body"),
        f'<body name="{n}/cap_seat" pos="0 0 {seat_z:.9g}">',
        f'<inertial pos="0 0 0" mass="{SEAT_MASS_KG}" diaginertia="1e-7 1e-7 1e-7"/>',
        f'<joint name="{n}/cap_turn" type="hinge" axis="0 0 1" range="0 {max_turn:.9g}" limited="true" '
        f'armature="{CAP_TURN_ARMATURE}" frictionloss="{friction:.9g}" damping="0.001"/>',
        f'<joint name="{n}/cap_rise" type="slide" axis="0 0 1" range="0 {pitch * (turns + THREAD_EXTRA_TURNS):.9g}" '
        f'limited="true" armature="{CAP_RISE_ARMATURE}" frictionloss="{CAP_RISE_FRICTION_N}"/>',
        "</body>",
        "</body>",
        # the cap: a free body, welded to the seat while threaded
        _world_body_open(ctx, f"{n}/cap", (0, 0, seat_z)),
        f'<freejoint name="{n}/cap_free"/>',
        f'<inertial pos="0 0 {cap_h / 2:.9g}" mass="{m_cap:.9g}" diaginertia="{_cylinder_inertia(m_cap, cap_r, cap_h)}"/>',
        f'<geom name="{n}/cap_geom" type="cylinder" pos="0 0 {cap_h / 2:.9g}" size="{cap_r:.9g} {cap_h / 2:.9g}" '
        f'rgba="0.92 0.92 0.95 1" class="object" {CAP_CONTACT} mass="0"/>',
        ctx.site("cap", (0, 0, cap_h)),
        "</body>",
    ])
    equalities = (
        f'<joint name="{n}/thread" joint1="{n}/cap_rise" joint2="{n}/cap_turn" '
        f'polycoef="0 {pitch / (2 * np.pi):.9g} 0 0 0" solref="{THREAD_SOLREF}" solimp="{STIFF_SOLIMP}"/>'
        f'<weld name="{n}/cap_hold" body1="{n}/cap_seat" body2="{n}/cap" solref="{THREAD_SOLREF}" solimp="{STIFF_SOLIMP}"/>')
    rules = [{"type": "release_equalities", "name": f"{n}/cap_release", "joint": f"{n}/cap_turn",
              "min_value": float(2 * np.pi * turns), "equalities": [f"{n}/thread", f"{n}/cap_hold"]}]
    return ObjectXml(body=body, assets=assets, equalities=equalities, runtime_rules=rules)


# --------------------------------------------------------------------------- water bottle

def _ring_plates(name: str, count: int, r_in: float, thickness: float, z0: float, z1: float,
                 r_in_top: float | None, rgba: str) -> list[str]:
    """Flat plates whose inner faces form a polygonal tube (or cone when r_in_top differs) from
    z0 to z1; each plate is as wide as the polygon at its wider end, so no gaps open."""
    r_top = r_in if r_in_top is None else r_in_top
    out = []
    dr, dz = r_top - r_in, z1 - z0
    slant = math.hypot(dr, dz)
    tilt = math.atan2(dr, dz)  # lean of the plate toward the axis (negative) or away
    half_w = (max(r_in, r_top) + thickness) * math.tan(math.pi / count) + 2e-4
    for i in range(count):
        a = 2 * math.pi * i / count
        radial = np.array([math.cos(a), math.sin(a), 0.0])
        tangent = np.array([-math.sin(a), math.cos(a), 0.0])
        along = math.sin(tilt) * radial + math.cos(tilt) * np.array([0, 0, 1.0])  # up the slant
        normal = np.cross(tangent, along)  # outward
        centre = ((r_in + r_top) / 2) * radial + np.array([0, 0, (z0 + z1) / 2]) + normal * thickness / 2
        R = np.column_stack([normal, tangent, along])
        out.append(f'<geom name="{name}_{i:02d}" type="box" pos="{_f(*centre)}" quat="{_quat(R)}" '
                   f'size="{thickness / 2:.9g} {half_w:.9g} {slant / 2:.9g}" rgba="{rgba}" class="object" mass="0"/>')
    return out


def _particle_lattice(count: int, radius: float, r_free: float, z0: float, z_max: float) -> np.ndarray:
    """count sphere centres on hexagonal layers inside a cylinder of radius r_free (centres within
    r_free - radius), first layer resting at z0; alternate layers shifted."""
    step = 2 * radius + PARTICLE_GAP_M
    limit = r_free - radius - PARTICLE_GAP_M
    pts: list[tuple[float, float, float]] = []
    layer = 0
    while len(pts) < count:
        z = z0 + radius + PARTICLE_GAP_M + layer * step
        if z > z_max - radius:
            raise ValueError(f"{count} particles of radius {radius} m do not fit below z={z_max:.3f} m "
                             f"(room for {len(pts)})")
        shift = (step / 2) * (layer % 2)
        n = int(limit / step) + 2
        layer_pts = []
        for j in range(-n, n + 1):
            for i in range(-n, n + 1):
                x = i * step + (j % 2) * step / 2 + shift
                y = j * step * math.sqrt(3) / 2 + shift * 0.5
                if math.hypot(x, y) <= limit:
                    layer_pts.append((x, y, z))
        if not layer_pts:
            raise ValueError(f"particles of radius {radius} m do not fit in a bottle of inner radius {r_free:.4f} m")
        layer_pts.sort(key=lambda p: (math.hypot(p[0], p[1]), math.atan2(p[1], p[0])))
        pts.extend(layer_pts[: count - len(pts)])
        layer += 1
    return np.array(pts)


def particle_mass_kg(radius: float) -> float:
    return WATER_DENSITY * 4 / 3 * math.pi * radius ** 3


def build_water_bottle(ctx: ObjectContext) -> ObjectXml:
    n = ctx.name
    h, d = ctx.size_m
    r = d / 2
    mouth_r = ctx.param("mouth_diameter_cm") / 200
    count = int(round(ctx.param("particles")))
    pr = ctx.param("particle_radius_m")
    if count < 1 or pr <= 0:
        raise _err(ctx, f"particles ({count}) must be >= 1 and particle_radius_m ({pr}) > 0")
    if not MIN_MOUTH_PARTICLES * 2 * pr <= 2 * mouth_r < d - 2 * WALL_M:
        raise _err(ctx, f"mouth_diameter_cm {mouth_r * 200:g} must be at least {MIN_MOUTH_PARTICLES:g} particle "
                        f"diameters ({MIN_MOUTH_PARTICLES * 2 * pr * 100:.3g} cm; narrower mouths jam the "
                        f"particles) and below the bottle's inner diameter ({(d - 2 * WALL_M) * 100:g} cm)")
    r_in = r - WALL_M
    neck_bottom = h - NECK_LENGTH_M
    shoulder_len = (r_in - mouth_r) * SHOULDER_SLOPE
    body_top = neck_bottom - shoulder_len
    if body_top < 0.4 * h:
        raise _err(ctx, f"height {h * 100:g} cm is too short for a shoulder and neck on a {d * 100:g} cm bottle")
    try:
        centres = _particle_lattice(count, pr, r_in, FLOOR_M, body_top)
    except ValueError as exc:
        raise _err(ctx, str(exc)) from None

    rgba = ctx.rgba
    geoms = [f'<geom name="{n}/geom" type="cylinder" pos="0 0 {FLOOR_M / 2:.9g}" size="{r:.9g} {FLOOR_M / 2:.9g}" '
             f'rgba="{rgba}" class="object" mass="0"/>']
    geoms += _ring_plates(f"{n}/wall", N_WALL, r_in, WALL_M, FLOOR_M / 2, body_top, None, rgba)
    geoms += _ring_plates(f"{n}/shoulder", N_WALL, r_in, WALL_M, body_top, neck_bottom, mouth_r, rgba)
    geoms += _ring_plates(f"{n}/neck", N_NECK, mouth_r, WALL_M, neck_bottom - 0.002, h, None, rgba)
    m = ctx.instance.mass_kg
    # thin-walled cylinder shell about its centre
    ixx = m * (6 * r * r + h * h) / 12
    body = "\n".join([
        ctx.root_open(free=True),
        f'<inertial pos="0 0 {0.45 * h:.9g}" mass="{m:.9g}" diaginertia="{_f(ixx, ixx, m * r * r)}"/>',
        *geoms,
        ctx.site("body"),
        ctx.site("mouth", (0, 0, h)),
        "</body>",
    ])
    pm = particle_mass_kg(pr)
    inertia = 0.4 * pm * pr * pr
    particles, names = [], []
    for i, c in enumerate(centres):
        pname = f"{n}/water_{i:03d}"
        names.append(pname)
        particles.append(
            f'<body name="{pname}" pos="{_f(*_to_world(ctx, c))}">'
            + "".join(f'<joint name="{pname}/{ax}" type="slide" axis="{v}" limited="false"/>'
                      for ax, v in (("x", "1 0 0"), ("y", "0 1 0"), ("z", "0 0 1"))) +
            f'<inertial pos="0 0 0" mass="{pm:.9g}" diaginertia="{_f(inertia, inertia, inertia)}"/>'
            f'<geom name="{pname}/geom" type="sphere" size="{pr:.9g}" condim="1" priority="2" '
            f'friction="0 0 0" solref="0.005 1" solimp="0.95 0.99 0.001" mass="0" rgba="0.25 0.5 0.95 1"/></body>')
    interior = ContainerSpec(body=n, shape="cylinder", floor=(0.0, 0.0, FLOOR_M), height=h - FLOOR_M, radius=r_in)
    return ObjectXml(body=body + "\n" + "\n".join(particles), particle_bodies=names, container=interior)


BUILDERS = {"capped_bottle": build_capped_bottle, "water_bottle": build_water_bottle}
