"""Surface finish of an object instance (Instance.surface): what the cameras see on its faces.

A "plain" object is one flat colour. Stereo matching finds nothing to match on a flat face that
is lit evenly (a saturated colour clips to one value), so the binocular camera sees such an object
only by its edges and shading, and which of its faces it sees changes with the placement. Real
printed cartons and labelled bottles carry texture; "printed" gives the object's geoms a fine
random print: MuJoCo's random-mark texture (the same texels in every process: its generator has a
fixed seed), square texels of PRINT_TEXEL_M on every face whatever the geom's size (texuniform),
darkened by PRINT_MARK where marked and multiplied by the geom's own colour, so that hue and
saturation stay the instance's. The print repeats every PRINT_TEXELS texels (0.4 m), more than any
object's face, so that stereo meets no periodic pattern on an object. Printing the object a
demonstration shows changes its pixels around the teacher's hands, and so its tracks a little:
open_box's cartons, printed, moved its keyposes enough for their replay to miss a short flap, where
the flick needs about a millimetre (BENCHMARKS.md, Perception, fourteenth session).
"""
from __future__ import annotations

import re
from dataclasses import replace

from .base import ObjectXml

PRINT_TEXELS = 64          # texture width and height
PRINT_TEXEL_M = 0.00625    # one texel on the object's faces (a few camera pixels at the table)
PRINT_MARKED = 0.4         # fraction of texels marked
PRINT_MARK = 0.65          # a marked texel's brightness, relative to the unmarked


def material_name(obj: str) -> str:
    return f"{obj}/print"


def print_assets(obj: str) -> str:
    mat, tex = material_name(obj), f"{obj}/print_tex"
    repeat = 1.0 / (PRINT_TEXELS * PRINT_TEXEL_M)
    return (f'<texture name="{tex}" type="2d" builtin="flat" mark="random" random="{PRINT_MARKED:g}" '
            f'width="{PRINT_TEXELS}" height="{PRINT_TEXELS}" rgb1="1 1 1" '
            f'markrgb="{PRINT_MARK:g} {PRINT_MARK:g} {PRINT_MARK:g}"/>'
            f'<material name="{mat}" texture="{tex}" texuniform="true" texrepeat="{repeat:.6g} {repeat:.6g}"/>')


_OBJECT_GEOM = re.compile(r'<geom\b(?![^>]*\bmaterial=)([^>]*\bclass="object")')


def apply_surface(obj: str, surface: str, xml: ObjectXml) -> ObjectXml:
    """xml with its surface finish: for "printed", every geom of class "object" (the object's own
    solid parts, not loose contents such as a bottle's water) without a material of its own gets
    the print; "plain" leaves xml as it is."""
    if surface == "plain":
        return xml
    if surface != "printed":
        raise ValueError(f"object {obj!r}: unknown surface {surface!r} (plain, printed)")
    body, count = _OBJECT_GEOM.subn(lambda m: f'<geom material="{material_name(obj)}"{m.group(1)}', xml.body)
    if count == 0:
        raise ValueError(f"object {obj!r}: surface 'printed' but its builder made no geom of class 'object'")
    return replace(xml, body=body, assets=xml.assets + print_assets(obj))
