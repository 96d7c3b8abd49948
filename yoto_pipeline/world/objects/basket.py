"""A woven basket resting mouth down (the `flip basket` task of the paper's appendix).

basket (length x width x height, cm): a light open box (floor and four walls of wall_m) placed
upside down: in the body frame the floor is the plate at the top (z from height - wall_m to height)
and the mouth is the open face on the table (z = 0). The site "<obj>/rim" sits at the mouth's
centre with its z axis pointing out of the mouth (down at first, body z turned 180 degrees about
x); flipping the basket turns that axis up. The sites "<obj>/wall_py" and "<obj>/wall_ny" sit at
the centres of the long walls' outer faces (y = +-width/2, half height), axes as the body's: hands
taught relative to them squeeze every instance the same way, about an axis at half height, so that
a basket turned over about it comes down mouth up where the hands set it down. Wider than the
80 mm jaws on both axes, it is non-prehensile: it is tipped over an edge, pushing or lifting one
side, or squeezed between two hands. Thin visual-only bands on the walls give it a woven look;
they do not collide.
"""
from __future__ import annotations

from . import ObjectBuildError
from .base import ContainerSpec, ObjectContext, ObjectXml
from .lidded_box import box_part, fmt, parts_xml

MOUTH_DOWN = (0.0, 1.0, 0.0, 0.0)  # 180 degrees about x
WEAVE_BANDS = 4


def build_basket(ctx: ObjectContext) -> ObjectXml:
    L, W, H = (float(v) for v in ctx.size_m)
    t = ctx.param("wall_m")
    n = ctx.name
    where = f"object {ctx.name!r} (basket, instance {ctx.instance.category!r})"
    if not 0.002 <= t <= 0.02:
        raise ObjectBuildError(f"{where}: wall_m {t} must lie in [0.002, 0.02]")
    if min(L, W) <= 0.09 or H < 0.04 or H < 4 * t:
        raise ObjectBuildError(f"{where}: size {ctx.instance.size_cm} cm: a basket must be wider than the "
                               f"80 mm jaws (length and width > 9 cm) and at least 4 cm tall")
    hx, hy = L / 2, W / 2
    parts = [
        box_part(f"{n}/floor", (-hx, -hy, H - t), (hx, hy, H)),
        box_part(f"{n}/wall_py", (-hx, hy - t, 0.0), (hx, hy, H - t)),
        box_part(f"{n}/wall_ny", (-hx, -hy, 0.0), (hx, -hy + t, H - t)),
        box_part(f"{n}/wall_px", (hx - t, -hy + t, 0.0), (hx, hy - t, H - t)),
        box_part(f"{n}/wall_nx", (-hx, -hy + t, 0.0), (-hx + t, hy - t, H - t)),
    ]
    r, g, b = ctx.instance.color
    dark = f"{r * 0.7:.4g} {g * 0.7:.4g} {b * 0.7:.4g} 1"
    bands = []
    band_h = (H - t) / (2 * WEAVE_BANDS + 1)
    e = 0.0006  # the bands stand this far out of the walls' outer faces
    for k in range(WEAVE_BANDS):
        z = band_h * (2 * k + 1.5)
        for pos, size in (((0, hy + e / 2), (hx, e / 2)), ((0, -hy - e / 2), (hx, e / 2)),
                          ((hx + e / 2, 0), (e / 2, hy)), ((-hx - e / 2, 0), (e / 2, hy))):
            bands.append(f'<geom type="box" pos="{pos[0]:.6g} {pos[1]:.6g} {z:.6g}" '
                         f'size="{size[0]:.6g} {size[1]:.6g} {band_h / 2:.6g}" rgba="{dark}" class="visual"/>')
    body = "\n".join([
        ctx.root_open(free=True),
        parts_xml(parts, ctx.instance.mass_kg, ctx.rgba),
        *bands,
        ctx.site("body"),
        ctx.site("rim", (0.0, 0.0, 0.0), fmt(MOUTH_DOWN)),
        ctx.site("wall_py", (0.0, hy, H / 2)),
        ctx.site("wall_ny", (0.0, -hy, H / 2)),
        "</body>",
    ])
    # interior: from the floor's inner face towards the mouth (the rim frame's z)
    inside = ContainerSpec(body=n, shape="box", floor=(0.0, 0.0, H - t), height=H - t,
                           half_xy=(hx - t, hy - t), quat=MOUTH_DOWN)
    return ObjectXml(body, container=inside)


BUILDERS = {"basket": build_basket}
