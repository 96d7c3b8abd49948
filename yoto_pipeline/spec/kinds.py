"""What each object kind is: its size layout, its tunable parameters, its named frames and joints.

This table is the one contract between the DSL (which validates names against it) and the world
builders (which must provide exactly these frames and joints). Sizes are in centimetres as the
paper's appendix reports them; parameters are SI unless their name says otherwise.
"""
from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class KindInfo:
    size_labels: tuple[str, ...]
    frames: tuple[str, ...]
    joints: tuple[str, ...] = ()
    params: dict[str, float] = field(default_factory=dict)
    description: str = ""

    @property
    def shape(self) -> str:
        return "cuboid" if len(self.size_labels) == 3 else "cylinder"


CUBOID = ("length", "width", "height")
CYLINDER = ("height", "diameter")

KINDS: dict[str, KindInfo] = {
    "box": KindInfo(CUBOID, ("body",), description="rigid cuboid, free on the table"),
    "cylinder": KindInfo(CYLINDER, ("body",), description="rigid upright cylinder, free on the table"),
    "drawer": KindInfo(
        CUBOID, ("body", "handle", "inner", "top"), ("slide",),
        {"travel_m": 0.16, "wall_m": 0.008, "handle_length_m": 0.08, "slide_damping": 2.0,
         "slide_friction_n": 6.0, "foot_friction": 0.25},
        "cabinet (free body, standing on a foot of foot_friction) with one drawer on a prismatic slide "
        "along +x; its slide friction exceeds the cabinet's hold on the table, so the cabinet must be "
        "stabilised; 'inner' is the drawer tray floor centre, 'top' the centre of the cabinet's top face"),
    "capped_bottle": KindInfo(
        CYLINDER, ("body", "cap"), ("cap_turn", "cap_rise"),
        {"cap_height_cm": 2.0, "cap_diameter_cm": 3.4, "thread_pitch_m": 0.003, "free_after_turns": 1.5,
         "cap_friction_torque_nm": 0.05},
        "bottle whose cap unscrews: turn coupled with rise, free after free_after_turns"),
    "water_bottle": KindInfo(
        CYLINDER, ("body", "mouth"), (),
        {"particles": 40, "particle_radius_m": 0.005, "mouth_diameter_cm": 3.2},
        "capless bottle filled with water particles"),
    "mug": KindInfo(
        CYLINDER, ("body", "handle", "mouth"), (),
        {"handle_size_cm": 4.0, "wall_m": 0.004},
        "open cylinder with a side handle"),
    "lidded_box": KindInfo(
        CUBOID, ("body", "lid", "skirt_py", "skirt_ny", "foot_py", "foot_ny"), (),
        {"lid_height_cm": 3.0, "lid_mass_kg": 0.08, "clearance_m": 0.002},
        "box whose loose lid lifts off; length, width, height of the closed box; 'skirt_py'/'skirt_ny' "
        "are the middles of the lower edges of the lid's long skirts (outer faces, +-y), 'foot_py'/"
        "'foot_ny' the points on the table right below them"),
    "flap_box": KindInfo(
        CUBOID, ("body", "flap_long_a", "flap_long_b", "flap_short_a", "flap_short_b"),
        ("flap_long_a", "flap_long_b", "flap_short_a", "flap_short_b"),
        {"long_flap_cm": 12.0, "short_flap_cm": 8.0, "spring_nm_per_rad": 0.02, "hinge_damping": 0.01,
         "overcentre_deg": 140.0},
        "delivery box with four hinged, spring-loaded flaps"),
    "pen": KindInfo(("length", "diameter"), ("body",), description="rigid pen lying on the table"),
    "cup": KindInfo(CYLINDER, ("body", "mouth"), (), {"wall_m": 0.003}, description="open pen cup"),
    "basket": KindInfo(
        CUBOID, ("body", "rim", "wall_py", "wall_ny"), (), {"wall_m": 0.006},
        "woven open basket, resting mouth down; flipping it turns the mouth up; 'wall_py'/'wall_ny' "
        "are the centres of the long walls' outer faces (+-y, half height)"),
}


def kind_names() -> list[str]:
    return sorted(KINDS)
