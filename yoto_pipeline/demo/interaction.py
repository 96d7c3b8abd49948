"""How the workcell's objects respond to the teacher's (visual-only) hands.

The objects keep their MuJoCo physics (gravity, contacts, springs, the cap's thread, water
particles); what the hands do to them is imposed kinematically, so that any task YAML works
without task-specific code:

* units: every object body with a free joint (a "free" unit: a box, a bottle, a loose lid, a cap)
  or with hinge/slide joints (a "part": a drawer tray, a flap, the cap's thread seat). Bodies
  without joints belong to the unit of their nearest ancestor unit. Water particles are never
  units.
* contacts are measured with each hand's probe: two invisible boxes the size of the robot's
  fingers at the hand's TCP (closed together, or open), so that a teaching written for the
  gripper touches what the gripper would touch.
* grasp: when a hand's grip closes (a grip event) on a unit its probe touches (the keyframe's ref
  preferred), a free unit moves rigidly with the hand until the grip opens; a part follows the hand:
  per frame, a 1-DoF search finds the joint value whose part pose best matches the hand's motion
  (joints coupled by an active joint equality, like the cap's thread, move together). A free unit
  held to a part by an active weld (a threaded cap) follows through that part until the weld is
  switched off (the runtime rule that frees the cap), and then moves freely with the hand.
* squeeze: two closed hands that are not grasping and both touch the same free unit carry it
  together (the average of what each hand's motion implies) until one of them leaves it (the lid,
  the basket).
* push: a part penetrated by a hand's probe (a flap lifted by closed fingers) is moved to the
  nearest joint value where it clears the probe; pushes only push.
* while a part is driven (grasped or pushed), the free unit it hangs on is pinned where it is
  (the teacher's other hand, or the object's weight, keeps the cabinet still).
Everything else is physics: released objects fall and settle, a pushed flap past its over-centre
swings down, particles pour. Driven degrees of freedom get their qpos interpolated over the
physics substeps of each frame, with the matching velocities, so contacts see a moving body.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from ..world.runtime import compile_runtime_rules, rules_of
from .hand_model import HANDS, HandGeometry

ENGAGE_TOL_M = 0.003      # a probe this close to a unit touches it
RELEASE_TOL_M = 0.006     # a squeezing probe this far from the unit has let go
PUSH_EPS_M = 0.0005       # penetration below this is not a push
ROT_SCALE_M = 0.05        # metres per radian in the follow cost
HINGE_WINDOW_RAD = 0.6
SLIDE_WINDOW_M = 0.06
PUSH_MAX = {"hinge": np.radians(40.0), "slide": 0.04}
PUSH_STEP = {"hinge": np.radians(1.0), "slide": 0.001}

FREE = int(mujoco.mjtJoint.mjJNT_FREE)
SLIDE = int(mujoco.mjtJoint.mjJNT_SLIDE)
HINGE = int(mujoco.mjtJoint.mjJNT_HINGE)
EQ_WELD = int(mujoco.mjtEq.mjEQ_WELD)
EQ_JOINT = int(mujoco.mjtEq.mjEQ_JOINT)


def _pose(pos, quat_wxyz) -> np.ndarray:
    T = np.eye(4)
    w, x, y, z = quat_wxyz
    T[:3, :3] = Rotation.from_quat([x, y, z, w]).as_matrix()
    T[:3, 3] = pos
    return T


def _quat_wxyz(R: np.ndarray) -> np.ndarray:
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])


def _angle(R: np.ndarray) -> float:
    c = (np.trace(R) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


def average_pose(poses: list[np.ndarray]) -> np.ndarray:
    if len(poses) == 1:
        return poses[0]
    T = np.eye(4)
    T[:3, 3] = np.mean([p[:3, 3] for p in poses], axis=0)
    T[:3, :3] = Rotation.from_matrix(np.array([p[:3, :3] for p in poses])).mean().as_matrix()
    return T


@dataclass
class Unit:
    body: int
    name: str
    obj: str
    kind: str                       # "free" | "part"
    geoms: np.ndarray               # collision geoms of the unit's bodies
    qadr: int = -1                  # free: qpos address of the free joint
    dadr: int = -1
    joints: list[int] = field(default_factory=list)   # part: its hinge/slide joints
    root: int = -1                  # part: body id of the free unit it hangs on (-1: world)


@dataclass
class Hold:
    unit: int
    rel: dict[str, np.ndarray]      # hand -> T_tcp^-1 T_body at engagement
    kind: str                       # "grasp" | "squeeze"


@dataclass
class Follow:
    hand: str
    part: int                       # body of the part unit whose joints move
    grasped: int                    # body the hand holds (the part, or a free unit welded to it)
    rel_hand: np.ndarray            # T_tcp^-1 T_grasped at engagement
    rel_part: np.ndarray | None     # composite: T_part^-1 T_grasped (the grasped free unit's weld)
    weld: int = -1                  # composite: the equality that ties the grasped unit to the part


class InteractionError(RuntimeError):
    pass


class ObjectWorld:
    """The objects of a demo model, driven by the hands and by physics."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, scene, hands: dict[str, HandGeometry],
                 fps: float):
        self.m, self.d = model, data
        self.scratch = mujoco.MjData(model)
        self.hands = hands
        self.fps = float(fps)
        self.substeps = max(1, int(round(1.0 / (self.fps * model.opt.timestep))))
        self.rules = compile_runtime_rules(model, rules_of(scene.objects))
        self.object_names = [o.name for o in scene.task.spec.objects]
        particles = {n for o in scene.objects.values() for n in o.particle_bodies}
        self.particle_ids = {mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in particles}
        self.units: dict[int, Unit] = {}
        self.unit_of_body: dict[int, int] = {}
        self._build_units()
        self.holds: dict[int, Hold] = {}
        self.follows: dict[str, Follow] = {}
        self.pushing: dict[str, int] = {}      # hand -> part body it pushed this frame (for ground truth)
        self.probe_ids = {h: np.array(g.ids["probe"]) for h, g in hands.items()}

    # ------------------------------------------------------------------ structure

    def _object_of(self, name: str) -> str | None:
        for obj in self.object_names:
            if name == obj or name.startswith(obj + "/"):
                return obj
        return None

    def _build_units(self) -> None:
        m = self.m
        for b in range(1, m.nbody):
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or ""
            obj = self._object_of(name)
            if obj is None or b in self.particle_ids:
                continue
            types = [int(m.jnt_type[j]) for j in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b])]
            if FREE in types:
                j = int(m.body_jntadr[b] + types.index(FREE))
                self.units[b] = Unit(b, name, obj, "free", np.zeros(0, int), int(m.jnt_qposadr[j]), int(m.jnt_dofadr[j]))
            elif any(t in (HINGE, SLIDE) for t in types):
                joints = [int(m.body_jntadr[b] + i) for i, t in enumerate(types) if t in (HINGE, SLIDE)]
                self.units[b] = Unit(b, name, obj, "part", np.zeros(0, int), joints=joints)
        for b in range(1, m.nbody):
            if b in self.particle_ids:
                continue
            a = b
            while a > 0 and a not in self.units:
                a = int(m.body_parentid[a])
            if a > 0:
                self.unit_of_body[b] = a
        for u in self.units.values():
            if u.kind == "part":
                a = int(m.body_parentid[u.body])
                while a > 0 and not (a in self.units and self.units[a].kind == "free"):
                    a = int(m.body_parentid[a])
                u.root = a if a > 0 else -1
        collide = (m.geom_contype != 0) | (m.geom_conaffinity != 0)
        owner = np.array([self.unit_of_body.get(int(b), -1) for b in m.geom_bodyid])
        for u in self.units.values():
            u.geoms = np.flatnonzero(collide & (owner == u.body))

    def unit_for_frame(self, site_or_body: str) -> int | None:
        """The unit of a keyframe's ref ("<object>" or "<object>/<frame>")."""
        m = self.m
        if site_or_body == "world":
            return None
        sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, site_or_body if "/" in site_or_body
                                else f"{site_or_body}/body")
        if sid >= 0:
            return self.unit_of_body.get(int(m.site_bodyid[sid]))
        bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, site_or_body)
        return self.unit_of_body.get(bid) if bid >= 0 else None

    # ------------------------------------------------------------------ geometry queries

    def body_pose(self, data: mujoco.MjData, body: int) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = data.xmat[body].reshape(3, 3)
        T[:3, 3] = data.xpos[body]
        return T

    def tcp_pose(self, data: mujoco.MjData, hand: str) -> np.ndarray:
        return self.body_pose(data, self.hands[hand].body)

    def distance(self, data: mujoco.MjData, hand: str, unit: int, distmax: float = 0.02) -> float:
        """Smallest signed distance between a hand's probe and a unit (distmax when farther)."""
        u = self.units[unit]
        if not len(u.geoms):
            return distmax
        m = self.m
        best = distmax
        for p in self.probe_ids[hand]:
            pc, pr = data.geom_xpos[p], m.geom_rbound[p]
            gap = np.linalg.norm(data.geom_xpos[u.geoms] - pc, axis=1) - m.geom_rbound[u.geoms] - pr
            for g in u.geoms[gap < best]:
                dist = mujoco.mj_geomDistance(m, data, int(p), int(g), best, None)
                if dist < best:
                    best = dist
        return float(best)

    def grasp_extent(self, hand: str, unit: int) -> tuple[float, float]:
        """Half extents (m) of the unit's geoms around the hand's TCP, along the TCP x and y."""
        m, d = self.m, self.d
        T = self.tcp_pose(d, hand)
        R, p = T[:3, :3], T[:3, 3]
        boxes = []
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
        for g in self.units[unit].geoms:
            c, h = m.geom_aabb[g, :3], m.geom_aabb[g, 3:]
            corners = c + signs * h
            world = corners @ d.geom_xmat[g].reshape(3, 3).T + d.geom_xpos[g]
            local = (world - p) @ R
            lo, hi = local.min(axis=0), local.max(axis=0)
            boxes.append((lo, hi, float(np.max(np.maximum(lo, -hi).clip(min=0)))))
        if not boxes:
            return 0.0, 0.0
        near = [b for b in boxes if np.all(b[0] <= 0.01) and np.all(b[1] >= -0.01)]
        if not near:
            near = [min(boxes, key=lambda b: b[2])]
        lo = np.min([b[0] for b in near], axis=0)
        hi = np.max([b[1] for b in near], axis=0)
        return float(max(-lo[0], hi[0], 0.0)), float(max(-lo[1], hi[1], 0.0))

    # ------------------------------------------------------------------ state

    def holding(self, hand: str) -> int | None:
        """The unit a hand grasps or squeezes (None if none)."""
        if hand in self.follows:
            return self.follows[hand].grasped
        for unit, hold in self.holds.items():
            if hand in hold.rel:
                return unit
        return None

    def _active_weld_to_part(self, body: int) -> tuple[int, int] | None:
        m, d = self.m, self.d
        for e in range(m.neq):
            if int(m.eq_type[e]) != EQ_WELD or not d.eq_active[e]:
                continue
            a, b = int(m.eq_obj1id[e]), int(m.eq_obj2id[e])
            other = b if a == body else a if b == body else None
            if other is None or other <= 0:
                continue
            unit = self.unit_of_body.get(other)
            if unit is not None and self.units[unit].kind == "part":
                return e, unit
        return None

    # ------------------------------------------------------------------ events

    def grasp(self, hand: str, ref: str | None) -> int | None:
        """The hand's grip closes: start holding what its probe touches. Returns the unit."""
        self.release(hand)
        d = self.d
        touching = {}
        for unit in self.units:
            dist = self.distance(d, hand, unit)
            if dist <= ENGAGE_TOL_M:
                touching[unit] = dist
        if not touching:
            return None
        preferred = self.unit_for_frame(ref) if ref else None
        unit = preferred if preferred in touching else min(touching, key=touching.get)
        T_hand = self.tcp_pose(d, hand)
        u = self.units[unit]
        if u.kind == "free":
            weld = self._active_weld_to_part(unit)
            if weld is not None:
                e, part = weld
                T_b = self.body_pose(d, unit)
                self.follows[hand] = Follow(hand, part, unit, np.linalg.inv(T_hand) @ T_b,
                                            np.linalg.inv(self.body_pose(d, part)) @ T_b, e)
            else:
                hold = self.holds.setdefault(unit, Hold(unit, {}, "grasp"))
                hold.kind = "grasp"
                hold.rel[hand] = np.linalg.inv(T_hand) @ self.body_pose(d, unit)
        else:
            self.follows[hand] = Follow(hand, unit, unit, np.linalg.inv(T_hand) @ self.body_pose(d, unit), None)
        return unit

    def release(self, hand: str) -> None:
        self.follows.pop(hand, None)
        for unit in list(self.holds):
            hold = self.holds[unit]
            if hand in hold.rel:
                if hold.kind == "squeeze":
                    del self.holds[unit]
                else:
                    del hold.rel[hand]
                    if not hold.rel:
                        del self.holds[unit]

    def update_squeezes(self, closed: dict[str, bool]) -> None:
        """Start or end two-hand squeezes (closed hands that grasp nothing), in the current state."""
        d = self.d
        for unit, hold in list(self.holds.items()):
            if hold.kind == "squeeze" and any(self.distance(d, h, unit) > RELEASE_TOL_M or not closed[h]
                                              for h in hold.rel):
                del self.holds[unit]
        free_hands = [h for h in HANDS if closed[h] and self.holding(h) is None]
        if len(free_hands) < 2:
            return
        for unit, u in self.units.items():
            if u.kind != "free" or unit in self.holds or not len(u.geoms):
                continue
            if all(self.distance(d, h, unit) <= ENGAGE_TOL_M for h in free_hands):
                # a squeeze has the hands on opposite sides of the unit, not both on one face
                centre = d.geom_xpos[u.geoms].mean(axis=0)
                a, b = (self.tcp_pose(d, h)[:3, 3] - centre for h in free_hands)
                if np.dot(a, b) >= 0:
                    continue
                rel = {h: np.linalg.inv(self.tcp_pose(d, h)) @ self.body_pose(d, unit) for h in free_hands}
                self.holds[unit] = Hold(unit, rel, "squeeze")
                return

    # ------------------------------------------------------------------ driving

    def _set_hands(self, data: mujoco.MjData, poses: dict[str, np.ndarray]) -> None:
        for h, T in poses.items():
            self.hands[h].set_pose(data, T)

    def _joint_range(self, j: int) -> tuple[float, float]:
        if self.m.jnt_limited[j]:
            return float(self.m.jnt_range[j, 0]), float(self.m.jnt_range[j, 1])
        return -np.inf, np.inf

    def _dependents(self, joints: list[int]) -> tuple[list[int], list[tuple[int, int, np.ndarray]]]:
        """Independent joints of a part, and (dependent, base, polycoef) from active joint equalities."""
        m, d = self.m, self.d
        deps = []
        for e in range(m.neq):
            if int(m.eq_type[e]) == EQ_JOINT and d.eq_active[e]:
                a, b = int(m.eq_obj1id[e]), int(m.eq_obj2id[e])
                if a in joints and b in joints:
                    deps.append((a, b, np.array(m.eq_data[e, :5])))
        dependent = {a for a, _, _ in deps}
        return [j for j in joints if j not in dependent], deps

    def _apply_joint(self, data: mujoco.MjData, j: int, q: float, deps) -> dict[int, float]:
        m = self.m
        out = {j: q}
        data.qpos[m.jnt_qposadr[j]] = q
        for a, b, c in deps:
            if b == j:
                x = q - m.qpos0[m.jnt_qposadr[b]]
                qa = m.qpos0[m.jnt_qposadr[a]] + sum(c[i] * x ** i for i in range(5))
                data.qpos[m.jnt_qposadr[a]] = qa
                out[a] = float(qa)
        return out

    def _scratch_from(self, free_targets: dict[int, np.ndarray], joint_targets: dict[int, float],
                      hands: dict[str, np.ndarray]) -> mujoco.MjData:
        s, m = self.scratch, self.m
        s.qpos[:] = self.d.qpos
        s.eq_active[:] = self.d.eq_active
        for unit, T in free_targets.items():
            u = self.units[unit]
            s.qpos[u.qadr:u.qadr + 3] = T[:3, 3]
            s.qpos[u.qadr + 3:u.qadr + 7] = _quat_wxyz(T[:3, :3])
        for j, q in joint_targets.items():
            s.qpos[m.jnt_qposadr[j]] = q
        self._set_hands(s, hands)
        mujoco.mj_kinematics(m, s)
        return s

    def _solve_follow(self, f: Follow, target: np.ndarray, free_targets, joint_targets, hands) -> dict[int, float]:
        m = self.m
        part = self.units[f.part]
        indep, deps = self._dependents(part.joints)
        s = self._scratch_from(free_targets, joint_targets, hands)
        result: dict[int, float] = {}

        def cost(j: int, q: float) -> float:
            self._apply_joint(s, j, q, deps)
            mujoco.mj_kinematics(m, s)
            T = self.body_pose(s, f.part)
            if f.rel_part is not None:
                T = T @ f.rel_part
            dp = np.linalg.norm(T[:3, 3] - target[:3, 3])
            return dp ** 2 + (ROT_SCALE_M * _angle(T[:3, :3].T @ target[:3, :3])) ** 2

        for _ in range(2 if len(indep) > 1 else 1):
            for j in indep:
                q0 = float(s.qpos[m.jnt_qposadr[j]])
                w = HINGE_WINDOW_RAD if int(m.jnt_type[j]) == HINGE else SLIDE_WINDOW_M
                lo_r, hi_r = self._joint_range(j)
                lo, hi = max(q0 - w, lo_r), min(q0 + w, hi_r)
                grid = np.linspace(lo, hi, 17)
                values = [cost(j, q) for q in grid]
                i = int(np.argmin(values))
                a, b = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
                g = (np.sqrt(5) - 1) / 2
                c1, c2 = b - g * (b - a), a + g * (b - a)
                f1, f2 = cost(j, c1), cost(j, c2)
                for _ in range(18):
                    if f1 < f2:
                        b, c2, f2 = c2, c1, f1
                        c1 = b - g * (b - a)
                        f1 = cost(j, c1)
                    else:
                        a, c1, f1 = c1, c2, f2
                        c2 = a + g * (b - a)
                        f2 = cost(j, c2)
                best = min([(values[i], grid[i]), (f1, c1), (f2, c2)])[1]
                result.update(self._apply_joint(s, j, float(best), deps))
        return result

    def _resolve_push(self, hand: str, part: int, s: mujoco.MjData) -> dict[int, float] | None:
        """Joint values that move a penetrated part clear of the hand's probe (None: no push).
        s is the scratch state of the frame's targets; a push is left applied to it."""
        m = self.m
        u = self.units[part]
        if self.distance(s, hand, part, 0.01) >= -PUSH_EPS_M:
            return None
        indep, deps = self._dependents(u.joints)
        if len(indep) != 1:
            return None
        j = indep[0]
        kind = "hinge" if int(m.jnt_type[j]) == HINGE else "slide"
        q0 = float(s.qpos[m.jnt_qposadr[j]])
        lo_r, hi_r = self._joint_range(j)

        def clear(q: float) -> bool:
            self._apply_joint(s, j, q, deps)
            mujoco.mj_kinematics(m, s)
            return self.distance(s, hand, part, 0.01) >= 0.0

        best = None
        for direction in (1.0, -1.0):
            inside = q0
            steps = int(PUSH_MAX[kind] / PUSH_STEP[kind])
            for k in range(1, steps + 1):
                q = q0 + direction * k * PUSH_STEP[kind]
                if q < lo_r or q > hi_r:
                    break
                if clear(q):
                    a, b = inside, q
                    for _ in range(6):
                        mid = (a + b) / 2
                        a, b = (a, mid) if clear(mid) else (mid, b)
                    if best is None or abs(b - q0) < abs(best - q0):
                        best = b
                    break
                inside = q
        if best is None:
            self._apply_joint(s, j, q0, deps)
            mujoco.mj_kinematics(m, s)
            return None
        out = self._apply_joint(s, j, best, deps)
        mujoco.mj_kinematics(m, s)
        return out

    def advance(self, hands_next: dict[str, np.ndarray]) -> None:
        """Simulate one frame: hands move to hands_next (TCP poses) over 1/fps seconds."""
        d = self.d
        free_targets: dict[int, np.ndarray] = {}
        joint_targets: dict[int, float] = {}
        # composite follows whose weld was switched off become rigid holds
        for hand, f in list(self.follows.items()):
            if f.weld >= 0 and not d.eq_active[f.weld]:
                del self.follows[hand]
                hold = self.holds.setdefault(f.grasped, Hold(f.grasped, {}, "grasp"))
                hold.rel[hand] = np.linalg.inv(self.tcp_pose(d, hand)) @ self.body_pose(d, f.grasped)
        for unit, hold in self.holds.items():
            free_targets[unit] = average_pose([hands_next[h] @ rel for h, rel in hold.rel.items()])
        for hand, f in self.follows.items():
            root = self.units[f.part].root
            if root > 0 and root not in free_targets:
                free_targets[root] = self.body_pose(d, root)   # pinned while its part is driven
            values = self._solve_follow(f, hands_next[hand] @ f.rel_hand, free_targets, joint_targets, hands_next)
            joint_targets.update(values)
            if f.rel_part is not None:
                s = self._scratch_from(free_targets, joint_targets, hands_next)
                free_targets[f.grasped] = self.body_pose(s, f.part) @ f.rel_part
        self.pushing = {}
        followed = {f.part for f in self.follows.values()}
        parts = [unit for unit, u in self.units.items() if u.kind == "part" and unit not in followed and len(u.geoms)]
        pushers = [hand for hand in HANDS if self.holding(hand) is None]
        s = self._scratch_from(free_targets, joint_targets, hands_next) if parts and pushers else None
        for hand in pushers:
            for unit in parts:
                u = self.units[unit]
                values = self._resolve_push(hand, unit, s)
                if values:
                    joint_targets.update(values)
                    self.pushing[hand] = unit
                    if u.root > 0 and u.root not in free_targets:
                        free_targets[u.root] = self.body_pose(d, u.root)
        self._step(free_targets, joint_targets, hands_next)

    def _step(self, free_targets: dict[int, np.ndarray], joint_targets: dict[int, float],
              hands_next: dict[str, np.ndarray]) -> None:
        m, d = self.m, self.d
        dt = 1.0 / self.fps
        n = self.substeps
        free = []
        for unit, T in free_targets.items():
            u = self.units[unit]
            p0 = d.qpos[u.qadr:u.qadr + 3].copy()
            q0 = d.qpos[u.qadr + 3:u.qadr + 7].copy()
            R0 = Rotation.from_quat([q0[1], q0[2], q0[3], q0[0]])
            R1 = Rotation.from_matrix(T[:3, :3])
            slerp = Slerp([0.0, 1.0], Rotation.concatenate([R0, R1]))
            v = (T[:3, 3] - p0) / dt
            w_local = (R0.inv() * R1).as_rotvec() / dt
            free.append((u, p0, T[:3, 3].copy(), slerp, v, w_local))
        joints = []
        for j, q in joint_targets.items():
            adr, dadr = int(m.jnt_qposadr[j]), int(m.jnt_dofadr[j])
            q0 = float(d.qpos[adr])
            joints.append((adr, dadr, q0, float(q), (float(q) - q0) / dt))
        self._set_hands(d, hands_next)
        for i in range(1, n + 1):
            s = i / n
            for u, p0, p1, slerp, v, w_local in free:
                d.qpos[u.qadr:u.qadr + 3] = p0 + (p1 - p0) * (s - 1.0 / n)
                x, y, z, w = slerp([s - 1.0 / n]).as_quat()[0]
                d.qpos[u.qadr + 3:u.qadr + 7] = (w, x, y, z)
                d.qvel[u.dadr:u.dadr + 3] = v
                d.qvel[u.dadr + 3:u.dadr + 6] = w_local
            for adr, dadr, q0, q1, rate in joints:
                d.qpos[adr] = q0 + (q1 - q0) * (s - 1.0 / n)
                d.qvel[dadr] = rate
            mujoco.mj_step(m, d)
            self.rules.apply(d)
        for u, p0, p1, slerp, v, w_local in free:
            d.qpos[u.qadr:u.qadr + 3] = p1
            x, y, z, w = slerp([1.0]).as_quat()[0]
            d.qpos[u.qadr + 3:u.qadr + 7] = (w, x, y, z)
            d.qvel[u.dadr:u.dadr + 3] = v
            d.qvel[u.dadr + 3:u.dadr + 6] = w_local
        for adr, dadr, q0, q1, rate in joints:
            d.qpos[adr] = q1
            d.qvel[dadr] = rate
        mujoco.mj_forward(m, d)

    def settle(self, seconds: float) -> None:
        """Let physics settle the initial state (nothing driven)."""
        steps = int(round(seconds / self.m.opt.timestep))
        for _ in range(steps):
            mujoco.mj_step(self.m, self.d)
            self.rules.apply(self.d)
        mujoco.mj_forward(self.m, self.d)
