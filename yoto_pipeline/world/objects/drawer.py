"""A cabinet with one drawer (the paper's `pull drawer` task).

Size length x width x height (cm) is the cabinet's outer box. The cabinet is a free body (box
shell open at +x: floor, top, two sides, back) of the instance's mass less the drawer's share; it
stands on its floor plate, whose table friction is foot_friction. The drawer is a child body on
the prismatic joint "<obj>/slide" along the body's +x (0 = closed, travel_m = fully open), with
slide_damping (N s/m) and slide_friction_n (N, Coulomb) so it stays where it is left. The slide's
friction exceeds what holds the cabinet on the table (foot_friction x weight), so pulling or
pushing the drawer without stabilising the cabinet drags the whole cabinet along.

Frames: "body" (footprint centre), "top" (centre of the cabinet's top face, on the cabinet, axes of
the body: a press keypose given in it fits cabinets of any height), "handle" (centre of the bar) and
"inner" (centre of the tray floor's upper face), the last two on the drawer, so they move with it.

The drawer is a tray (floor, sides, back) with a front panel flush with the cabinet's front and a
bar handle: a bar of handle_length_m along y, HANDLE_BAR_DZ tall, HANDLE_BAR_DX deep, held
HANDLE_STANDOFF in front of the panel by two posts at its ends. Between the posts there is room
for 22 mm wide fingers, and behind the bar for a finger's thickness, so the bar can be pinched with
the jaws opening vertically (approach along -x) or along x (approach from above).
"""
from __future__ import annotations

from . import ObjectBuildError
from .base import ContainerSpec, ObjectContext, ObjectXml
from .lidded_box import box_part, parts_xml

HANDLE_BAR_DX = 0.02     # bar depth along x (m)
HANDLE_BAR_DZ = 0.024    # bar height along z: what vertically opening jaws pinch (m)
HANDLE_STANDOFF = 0.032  # free gap between the front panel and the bar's back face (m)
HANDLE_POST = 0.012      # post width along y and height along z (m)
CLEARANCE = 0.003        # gap between the drawer and the cabinet's inner faces (m)
DRAWER_MASS_SHARE = 0.25  # fraction of the instance mass in the drawer (tray, front, handle)


class DrawerGeometry:
    """The numbers of one drawer instance (m), cabinet body frame, drawer closed."""

    def __init__(self, ctx: ObjectContext):
        self.length, self.width, self.height = (float(v) for v in ctx.size_m)
        self.wall = ctx.param("wall_m")
        self.travel = ctx.param("travel_m")
        self.handle_length = ctx.param("handle_length_m")
        L, W, H, t, c = self.length, self.width, self.height, self.wall, CLEARANCE
        where = f"object {ctx.name!r} (drawer, instance {ctx.instance.category!r})"
        if not 0.003 <= t <= 0.03:
            raise ObjectBuildError(f"{where}: wall_m {t} must lie in [0.003, 0.03]")
        if min(L, W) < 0.12 or H < 0.08:
            raise ObjectBuildError(f"{where}: size {ctx.instance.size_cm} cm is too small; a drawer needs "
                                   f"length and width >= 12 cm and height >= 8 cm")
        # tray, closed: from just in front of the back wall to the front panel's inner face
        self.tray_x0 = -L / 2 + t + c
        self.front_x0 = L / 2 - t
        self.tray_y = W / 2 - t - c
        self.tray_z0 = t + c
        self.tray_top = H - t - c
        self.tray_length = self.front_x0 - self.tray_x0
        if not 0.03 <= self.travel <= self.tray_length - 0.03:
            raise ObjectBuildError(f"{where}: travel_m {self.travel} must lie in [0.03, "
                                   f"{self.tray_length - 0.03:.3f}] (the tray is {self.tray_length:.3f} m long)")
        free_span = self.handle_length - 2 * HANDLE_POST
        if free_span < 0.03 or self.handle_length > 2 * self.tray_y:
            raise ObjectBuildError(f"{where}: handle_length_m {self.handle_length} must leave >= 3 cm between "
                                   f"its posts and fit the front ({2 * self.tray_y:.3f} m wide)")
        self.floor_top = self.tray_z0 + t
        self.handle_x = L / 2 + HANDLE_STANDOFF + HANDLE_BAR_DX / 2
        self.handle_z = (self.tray_z0 + self.tray_top) / 2
        # tray interior (the "inner" frame sits on its floor, at its centre)
        self.inner_x = (self.tray_x0 + t + self.front_x0) / 2
        self.inner_half = ((self.front_x0 - self.tray_x0 - t) / 2, self.tray_y - t)
        self.inner_height = self.tray_top - self.floor_top
        self.mass = ctx.instance.mass_kg
        self.foot_friction = ctx.param("foot_friction")


def build_drawer(ctx: ObjectContext) -> ObjectXml:
    g = DrawerGeometry(ctx)
    n = ctx.name
    L, W, H, t = g.length, g.width, g.height, g.wall
    foot = (f'priority="2" friction="{g.foot_friction:.6g} 0.005 0.0001"')
    shell = [
        box_part(f"{n}/foot", (-L / 2, -W / 2, 0), (L / 2, W / 2, t), extra=foot),
        box_part(f"{n}/top", (-L / 2, -W / 2, H - t), (L / 2, W / 2, H)),
        box_part(f"{n}/side_py", (-L / 2, W / 2 - t, t), (L / 2, W / 2, H - t)),
        box_part(f"{n}/side_ny", (-L / 2, -W / 2, t), (L / 2, -W / 2 + t, H - t)),
        box_part(f"{n}/back", (-L / 2, -W / 2 + t, t), (-L / 2 + t, W / 2 - t, H - t)),
    ]
    x0, xf, y, z0, zt = g.tray_x0, g.front_x0, g.tray_y, g.tray_z0, g.tray_top
    hl = g.handle_length
    bar_x0 = L / 2 + HANDLE_STANDOFF
    hz = g.handle_z
    tray = [
        box_part(f"{n}/tray_floor", (x0, -y, z0), (xf, y, z0 + t)),
        box_part(f"{n}/tray_side_py", (x0, y - t, z0 + t), (xf, y, zt)),
        box_part(f"{n}/tray_side_ny", (x0, -y, z0 + t), (xf, -y + t, zt)),
        box_part(f"{n}/tray_back", (x0, -y + t, z0 + t), (x0 + t, y - t, zt)),
        box_part(f"{n}/front", (xf, -y, z0), (L / 2, y, zt)),
        box_part(f"{n}/handle_post_py", (L / 2, hl / 2 - HANDLE_POST, hz - HANDLE_POST / 2),
                 (bar_x0, hl / 2, hz + HANDLE_POST / 2)),
        box_part(f"{n}/handle_post_ny", (L / 2, -hl / 2, hz - HANDLE_POST / 2),
                 (bar_x0, -hl / 2 + HANDLE_POST, hz + HANDLE_POST / 2)),
        box_part(f"{n}/handle", (bar_x0, -hl / 2, hz - HANDLE_BAR_DZ / 2),
                 (bar_x0 + HANDLE_BAR_DX, hl / 2, hz + HANDLE_BAR_DZ / 2)),
    ]
    r, gr, b = ctx.instance.color
    tray_rgba = f"{min(1.0, r * 1.2 + 0.05):.4g} {min(1.0, gr * 1.2 + 0.05):.4g} {min(1.0, b * 1.2 + 0.05):.4g} 1"
    damping = ctx.param("slide_damping")
    friction = ctx.param("slide_friction_n")
    body = "\n".join([
        ctx.root_open(free=True),
        parts_xml(shell, g.mass * (1 - DRAWER_MASS_SHARE), ctx.rgba),
        ctx.site("body"),
        ctx.site("top", (0.0, 0.0, H)),
        f'<body name="{n}/drawer" pos="0 0 0">',
        f'<joint name="{n}/slide" type="slide" axis="1 0 0" range="0 {g.travel:.6g}" damping="{damping:.6g}" '
        f'frictionloss="{friction:.6g}" armature="0.05"/>',
        parts_xml(tray, g.mass * DRAWER_MASS_SHARE, tray_rgba),
        ctx.site("handle", (g.handle_x, 0.0, hz)),
        ctx.site("inner", (g.inner_x, 0.0, g.floor_top)),
        "</body>",
        "</body>",
    ])
    excludes = f'<exclude body1="{n}" body2="{n}/drawer"/>'
    tray_inside = ContainerSpec(body=f"{n}/drawer", shape="box", floor=(g.inner_x, 0.0, g.floor_top),
                                height=g.inner_height, half_xy=g.inner_half)
    return ObjectXml(body, excludes=excludes, container=tray_inside)


BUILDERS = {"drawer": build_drawer}
