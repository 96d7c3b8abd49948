"""Arm-arm and arm-scene collision checks with MuJoCo's own collision detection.

A configuration (qL, qR) is set on a scratch MjData of the scene's model (the objects where the
caller's state has them), forward kinematics and collision detection run, and the contacts that
involve an arm geom are classified:

- arm_arm:   a geom of L touches a geom of R;
- self:      two geoms of one arm touch (pairs close along the chain are excluded in the model);
- arm_scene: an arm geom touches the table or an object.

Intended contacts are not collisions: an arm's fingers and finger pads on the object its keypose
refers to (grasping, pressing, pushing it: allowed from first contact to the end of the move, or
all along for an arm holding its pose), and any part of its gripper on an object it holds. The
table is never intended for arm links. Particles (water) are no obstacles. Objects an arm holds
move with its TCP in the scratch state, so the other arm sees them where they are carried.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass

import mujoco
import numpy as np

from ..world.robot import ARMS


@dataclass(frozen=True)
class Collision:
    kind: str          # "arm_arm", "arm_scene" or "self"
    arm: str           # arm owning geom1 ("LR" for arm_arm)
    geom1: str
    geom2: str
    body1: str
    body2: str
    distance_m: float  # signed contact distance: negative is penetration
    time_s: float | None = None  # seconds into the checked trajectory (None: a configuration check)

    def describe(self) -> str:
        when = f" at t={self.time_s:.3f} s" if self.time_s is not None else ""
        return (f"{self.kind} collision{when}: {self.geom1} ({self.body1}) with {self.geom2} ({self.body2}), "
                f"distance {self.distance_m * 1e3:.1f} mm")


@dataclass(frozen=True)
class HeldObject:
    """An object an arm holds, with the pose of the body it carries in the TCP frame.
    rigid: the fingers hold a free body (the object's root, or a loose part such as a lid), which
    follows the TCP; False for a part of a mechanism (a drawer's handle), which the scratch state
    cannot follow."""
    object: str
    T_tcp_object: np.ndarray      # pose of the carried body in the TCP frame
    rigid: bool = True
    body: int = -1                # the carried (free, root) body; -1: the object's root body


class CollisionChecker:
    """Collision queries on a scratch copy of a scene's state.

    clearance_m > 0 also reports arm geoms that come closer than that to anything (a model copy
    with that contact margin on the arm geoms); 0 reports penetration only, deeper than
    tolerance_m (geoms resting on each other touch at a distance of about zero).

    A gripper holding a part of a mechanism (a drawer's handle) drives it, which the scratch state
    cannot follow (a drawer sliding with its contents): the arm's contacts with that object and
    its gripper's with any object are left to the physics then; its links against other objects,
    the table and the other arm are still checked.
    """

    def __init__(self, scene, clearance_m: float = 0.0, tolerance_m: float = 5e-4):
        self.scene = scene
        model = scene.model
        if clearance_m > 0:
            model = copy.deepcopy(scene.model)
        self.model = model
        self.data = mujoco.MjData(model)
        self.clearance_m = float(clearance_m)
        self.tolerance_m = float(tolerance_m)
        self.initial_qpos = scene.make_data().qpos.copy()
        m = model
        self.geom_names = [m.geom(g).name or f"geom{g}" for g in range(m.ngeom)]
        self.geom_id = {n: g for g, n in enumerate(self.geom_names)}
        self.body_names = [m.body(b).name for b in range(m.nbody)]
        body_of = m.geom_bodyid
        self.arm_of = np.full(m.ngeom, "", dtype=object)
        self.finger_geoms = {a: set() for a in ARMS}
        self.gripper_geoms = {a: set() for a in ARMS}
        for g in range(m.ngeom):
            body = self.body_names[body_of[g]]
            for a in ARMS:
                if body.startswith(f"{a}/"):
                    self.arm_of[g] = a
                    if body in (f"{a}/finger_left_body", f"{a}/finger_right_body"):
                        self.finger_geoms[a].add(g)
                        self.gripper_geoms[a].add(g)
                    elif body == f"{a}/gripper":
                        self.gripper_geoms[a].add(g)
        if clearance_m > 0:
            arm_geoms = [g for g in range(m.ngeom) if self.arm_of[g]]
            m.geom_margin[arm_geoms] = clearance_m
        objects = [o.name for o in scene.task.spec.objects]
        self.object_of = np.full(m.ngeom, None, dtype=object)
        for g in range(m.ngeom):
            root = self.body_names[m.body_rootid[body_of[g]]]
            for o in objects:
                if root == o or root.startswith(f"{o}/"):
                    self.object_of[g] = o
        # particles (water) are no obstacle: an arm wading through spilled water is not a collision
        particle_bodies = {b for ox in scene.objects.values() for b in getattr(ox, "particle_bodies", [])}
        self.ignored = np.array([self.body_names[body_of[g]] in particle_bodies for g in range(m.ngeom)])
        self._on_arm = self.arm_of != ""
        self.free_qpos_adr: dict[str, int] = {}
        for o in objects:
            jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"{o}/free")
            if jid >= 0 and m.jnt_type[jid] == mujoco.mjtJoint.mjJNT_FREE:
                self.free_qpos_adr[o] = int(m.jnt_qposadr[jid])
        # every free root body of an object (its root, loose parts such as a lid, particles)
        self.free_body_qpos: dict[int, int] = {}
        for j in range(m.njnt):
            b = int(m.jnt_bodyid[j])
            name = self.body_names[b]
            if (m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE and m.body_parentid[b] == 0
                    and any(name == o or name.startswith(f"{o}/") for o in objects)):
                self.free_body_qpos[b] = int(m.jnt_qposadr[j])
        self.arm_qpos_adr = scene.arm_qpos_adr
        self.tcp_site = {a: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{a}/tcp") for a in ARMS}

    # ------------------------------------------------------------------ helpers
    def tcp_pose(self, data: mujoco.MjData, arm: str) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = data.site_xmat[self.tcp_site[arm]].reshape(3, 3)
        T[:3, 3] = data.site_xpos[self.tcp_site[arm]]
        return T

    def held_from_state(self, data: mujoco.MjData, holding: dict[str, str | None],
                        bodies: dict[str, set[int]] | None = None) -> dict[str, HeldObject]:
        """HeldObject records for the objects each arm holds, from a live state. The carried body
        is the one the arm's fingers touch now (else `bodies`, those they touched when closing,
        else the object's root): a free root body rides along rigidly; anything else is part of a
        mechanism."""
        out = {}
        for arm, obj in holding.items():
            if obj is None:
                continue
            gripped = self.pad_bodies(data, arm) or set((bodies or {}).get(arm, ())) or {int(data.body(obj).id)}
            roots = {int(self.model.body_rootid[b]) for b in gripped}
            rigid = all(b in roots and b in self.free_body_qpos for b in gripped)
            body = min(roots) if rigid else int(data.body(obj).id)
            T_body = np.eye(4)
            T_body[:3, :3] = np.asarray(data.xmat[body]).reshape(3, 3)
            T_body[:3, 3] = data.xpos[body]
            out[arm] = HeldObject(obj, np.linalg.inv(self.tcp_pose(data, arm)) @ T_body, rigid, body)
        return out

    def pad_bodies(self, data: mujoco.MjData, arm: str) -> set[int]:
        """Object bodies the arm's finger pads and fingers touch in a live state."""
        out = set()
        for i in range(data.ncon):
            c = data.contact[i]
            for g, o in ((c.geom1, c.geom2), (c.geom2, c.geom1)):
                if g in self.finger_geoms[arm] and self.object_of[o] is not None:
                    out.add(int(self.model.geom_bodyid[o]))
        return out

    def _set_state(self, q: dict[str, np.ndarray], base_qpos: np.ndarray | None,
                   held: dict[str, HeldObject] | None) -> None:
        m, d = self.model, self.data
        d.qpos[:] = self.initial_qpos if base_qpos is None else base_qpos
        for arm, qa in q.items():
            d.qpos[self.arm_qpos_adr[arm]] = qa
        mujoco.mj_kinematics(m, d)
        if held:
            moved = False
            for arm, h in held.items():
                body = h.body if h.body >= 0 else int(m.body(h.object).id)
                adr = self.free_body_qpos.get(body)
                if adr is None or not h.rigid:
                    continue  # mechanisms and fixed-base objects stay where they are
                T = self.tcp_pose(d, arm) @ h.T_tcp_object
                quat = np.empty(4)
                mujoco.mju_mat2Quat(quat, T[:3, :3].reshape(-1))
                d.qpos[adr:adr + 3] = T[:3, 3]
                d.qpos[adr + 3:adr + 7] = quat
                moved = True
            if moved:
                mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)

    def _held_geoms(self, held: dict[str, HeldObject], held_ref: dict[str, set[str]] | None) -> dict[int, str]:
        """geom -> arm for the geoms of rigid held bodies whose contacts with the arm's held_ref
        objects are checked."""
        out: dict[int, str] = {}
        m = self.model
        for arm, refs in (held_ref or {}).items():
            h = held.get(arm)
            if h is None or not h.rigid or not refs:
                continue
            body = h.body if h.body >= 0 else int(m.body(h.object).id)
            for g in range(m.ngeom):
                if int(m.body_rootid[m.geom_bodyid[g]]) == body:
                    out[g] = arm
        return out

    def _classify(self, allowed: dict[str, set[str]], held: dict[str, HeldObject],
                  time_s: float | None, data: mujoco.MjData | None = None,
                  gripper_allowed: dict[str, set[str]] | None = None,
                  held_ref: dict[str, set[str]] | None = None) -> list[Collision]:
        """Unintended contacts of the current contact list. held_ref: per arm, objects that the
        rigid object it holds must not touch (reported as kind "held_scene", geom1 the held one's)."""
        d = self.data if data is None else data
        gripper_allowed = gripper_allowed or {}
        found: dict[tuple[int, int], Collision] = {}
        limit = self.clearance_m if self.clearance_m > 0 else -self.tolerance_m
        held_geoms = self._held_geoms(held, held_ref) if held_ref else {}
        if not d.ncon:
            return []
        # only contacts closer than the limit that involve an arm (or a checked held body) need a look:
        # most of the list is the objects resting on the table and on each other
        pairs = d.contact.geom
        near = d.contact.dist < limit
        mask = self._on_arm[pairs].any(axis=1)
        if held_geoms:
            mask |= np.isin(pairs, list(held_geoms)).any(axis=1)
        for i in np.flatnonzero(near & mask):
            c = d.contact[int(i)]
            g1, g2 = int(c.geom1), int(c.geom2)
            a1, a2 = self.arm_of[g1], self.arm_of[g2]
            if not a1 and not a2:
                if held_geoms:
                    if g1 not in held_geoms:
                        g1, g2 = g2, g1
                    arm = held_geoms.get(g1)
                    if (arm is not None and g2 not in held_geoms and not self.ignored[g2]
                            and self.object_of[g2] in held_ref.get(arm, ())
                            and self.object_of[g2] != held[arm].object):
                        key = (min(g1, g2), max(g1, g2))
                        prev = found.get(key)
                        if prev is None or c.dist < prev.distance_m:
                            m = self.model
                            found[key] = Collision("held_scene", arm, self.geom_names[g1], self.geom_names[g2],
                                                   self.body_names[m.geom_bodyid[g1]],
                                                   self.body_names[m.geom_bodyid[g2]], float(c.dist), time_s)
                continue
            if not a1:  # put the arm geom first
                g1, g2, a1, a2 = g2, g1, a2, a1
            if self.ignored[g2]:
                continue
            if a2 and a2 != a1:
                kind, arm = "arm_arm", "LR"
            elif a2 == a1:
                kind, arm = "self", a1
            else:
                obj = self.object_of[g2]
                if obj is not None:
                    if obj in allowed.get(a1, ()) and g1 in self.finger_geoms[a1]:
                        continue
                    if g1 in self.gripper_geoms[a1] and (
                            (a1 in held and held[a1].object == obj) or obj in gripper_allowed.get(a1, ())):
                        continue
                    if a1 in held and not held[a1].rigid and (obj == held[a1].object or g1 in self.gripper_geoms[a1]):
                        continue  # driving a mechanism: see the class notes
                kind, arm = "arm_scene", a1
            key = (min(g1, g2), max(g1, g2))
            prev = found.get(key)
            if prev is None or c.dist < prev.distance_m:
                m = self.model
                found[key] = Collision(kind, arm, self.geom_names[g1], self.geom_names[g2],
                                       self.body_names[m.geom_bodyid[g1]], self.body_names[m.geom_bodyid[g2]],
                                       float(c.dist), time_s)
        return list(found.values())

    # ------------------------------------------------------------------ queries
    def contacts_in(self, data: mujoco.MjData, allowed: dict[str, set[str]] | None = None,
                    holding: dict[str, str | None] | None = None, time_s: float | None = None) -> list[Collision]:
        """Unintended arm contacts present in a live state (its contact list, from its last step)."""
        held = {a: HeldObject(o, np.eye(4)) for a, o in (holding or {}).items() if o is not None}
        return self._classify(allowed or {}, held, time_s, data)

    def check(self, q: dict[str, np.ndarray], base_qpos: np.ndarray | None = None,
              allowed: dict[str, set[str]] | None = None, held: dict[str, HeldObject] | None = None,
              time_s: float | None = None, gripper_allowed: dict[str, set[str]] | None = None,
              held_ref: dict[str, set[str]] | None = None) -> list[Collision]:
        """Collisions of the arms at configurations q (arm -> 6 joint angles; an arm left out stays
        where base_qpos has it). base_qpos: full scene qpos for the objects (default: the initial
        state). allowed: per arm, objects its fingers may touch; gripper_allowed: objects any part
        of its gripper may touch. held: per arm, object it carries; held_ref: per arm, objects the
        (rigid) object it carries must not touch (kind "held_scene")."""
        held = held or {}
        self._set_state(q, base_qpos, held)
        return self._classify(allowed or {}, held, time_s, gripper_allowed=gripper_allowed, held_ref=held_ref)

    def check_trajectory(self, trajectories: dict, q_hold: dict[str, np.ndarray],
                         base_qpos: np.ndarray | None = None, allowed: dict[str, set[str]] | None = None,
                         held: dict[str, HeldObject] | None = None, max_joint_step_rad: float = 0.01,
                         arriving: dict[str, set[str]] | None = None,
                         gripper_allowed: dict[str, set[str]] | None = None,
                         held_ref: dict[str, set[str]] | None = None,
                         held_ref_free_m: tuple[float, float] = (0.0, 0.0)) -> list[Collision]:
        """Collisions along simultaneous trajectories (arms in q_hold keep their configuration),
        sampled so that no joint moves more than max_joint_step_rad between checks. Each geom pair
        is reported once, at the first time it collides.

        allowed: per arm, objects its fingers may touch all along. arriving: per arm, objects its
        fingers may touch only from the moment they make contact to the end of the move (the
        object the keypose goes to: the contact must persist to the end -- touching it on the way
        and separating again is a collision).

        held_ref: per arm, objects the rigid object it holds must not touch (the object its keypose
        refers to: carrying something over it must not drag it along), except while the arm's TCP
        is within held_ref_free_m = (leaving, arriving) metres of its start / final position (the
        held object leaving a rest on it, or set down on it at the end of the move)."""
        held = held or {}
        allowed = allowed or {}
        arriving = arriving or {}
        held_ref = {a: set(v) for a, v in (held_ref or {}).items() if v and a in held and held[a].rigid}
        if not trajectories:
            return self.check(q_hold, base_qpos, allowed, held, 0.0, gripper_allowed)
        duration = max(t.duration for t in trajectories.values())
        n = 1
        for t in trajectories.values():
            n = max(n, t.path_sample_count(max_joint_step_rad))
        times = np.linspace(0.0, duration, n + 1)
        ends: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        if held_ref:
            tcp_at = []
            for ts in (0.0, duration):
                q = dict(q_hold)
                for arm, traj in trajectories.items():
                    q[arm] = traj.at(float(ts))[0]
                self._set_state(q, base_qpos, None)
                tcp_at.append({a: self.data.site_xpos[self.tcp_site[a]].copy() for a in held_ref})
            ends = {a: (tcp_at[0][a], tcp_at[1][a]) for a in held_ref}
        permissive = {a: set(allowed.get(a, ())) | set(arriving.get(a, ())) for a in set(allowed) | set(arriving)}
        first: dict[tuple[str, str], Collision] = {}
        arrival_hits: dict[tuple[str, str], list[tuple[int, Collision]]] = {}
        for i, ts in enumerate(times):
            q = dict(q_hold)
            for arm, traj in trajectories.items():
                q[arm] = traj.at(float(ts))[0]
            self._set_state(q, base_qpos, held)
            strict = {(c.geom1, c.geom2): c for c in self._classify(allowed, held, float(ts), None, gripper_allowed)}
            if held_ref:
                active = {}
                for a, refs in held_ref.items():
                    p = self.data.site_xpos[self.tcp_site[a]]
                    p0, p1 = ends[a]
                    if (np.linalg.norm(p - p0) > held_ref_free_m[0]
                            and np.linalg.norm(p - p1) > held_ref_free_m[1]):
                        active[a] = refs
                if active:
                    for c in self._classify(allowed, held, float(ts), None, gripper_allowed, active):
                        if c.kind == "held_scene":
                            first.setdefault((c.geom1, c.geom2), c)
            loose = ({(c.geom1, c.geom2) for c in self._classify(permissive, held, float(ts), None, gripper_allowed)}
                     if arriving else set(strict))
            for key, col in strict.items():
                if key in loose:
                    first.setdefault(key, col)
                else:  # allowed only as an arrival: decide once the whole move is known
                    arrival_hits.setdefault(key, []).append((i, col))
        for key, hits in arrival_hits.items():
            idx = [i for i, _ in hits]
            # the contiguous run of contact that reaches the last sample is the arrival
            hit = set(idx)
            run_start = n + 1
            while run_start - 1 >= 0 and (run_start - 1) in hit:
                run_start -= 1
            early = [c for i, c in hits if i < run_start]
            if early:
                first.setdefault(key, early[0])
        return sorted(first.values(), key=lambda c: (c.time_s or 0.0, c.geom1, c.geom2))

    def touched_objects(self, data: mujoco.MjData, arm: str) -> set[str]:
        """Objects any gripper geom of the arm touches in a live state."""
        out = set()
        for i in range(data.ncon):
            c = data.contact[i]
            for g, o in ((c.geom1, c.geom2), (c.geom2, c.geom1)):
                if g in self.gripper_geoms[arm] and self.object_of[o] is not None:
                    out.add(self.object_of[o])
        return out
