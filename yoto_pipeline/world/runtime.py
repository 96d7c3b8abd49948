"""Runtime rules: state changes of a scene that MJCF cannot express, applied while simulating.

An object builder lists its rules in ObjectXml.runtime_rules, each a dict. One rule type exists:

    {"type": "release_equalities",
     "name": "<object>/<rule>",             # for logs and errors
     "joint": "<object>/<joint>",           # a hinge or slide (1-dof) joint of the scene
     "min_value": float,                    # joint position (rad or m) at or beyond which it fires
     "equalities": ["<object>/<eq>", ...]}  # equality constraints switched off when it fires

It is one-way and its state lives in MjData.eq_active: once fired, the equalities stay off until
mj_resetData (or Scene.reset) restores eq_active0. The capped bottle uses it to free its cap
after free_after_turns turns.

The executor (and anything else that steps a scene: demo renderer, rollouts, evaluation) calls
apply_runtime_rules(scene, data) after every mj_step, or at least every few steps (10 steps,
20 ms, is fine: a cap turning 180 deg/s overshoots its release by under 4 deg). The first call
compiles the rules of the scene into index arrays and caches them on the Scene; later calls cost
a few array reads. A scene without rules returns at once. Code that compiles its own, extended
model from Scene.xml (a test harness adding a gripper) compiles the rules against that model:
compile_runtime_rules(model, rules_of(scene.objects)).apply(data).
"""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

RULE_TYPES = ("release_equalities",)
_CACHE_ATTR = "_runtime_rules_compiled"


class RuntimeRuleError(ValueError):
    """A runtime rule that names missing joints/equalities or has a malformed field."""


@dataclass(frozen=True)
class CompiledRules:
    names: tuple[str, ...]
    qpos_adr: np.ndarray          # (n_rules,) joint position address
    min_value: np.ndarray         # (n_rules,)
    eq_ids: tuple[np.ndarray, ...]

    def apply(self, data: mujoco.MjData) -> list[str]:
        """Fire every armed rule whose joint has reached its value; the names of those fired now."""
        if not self.names:
            return []
        fired = []
        reached = data.qpos[self.qpos_adr] >= self.min_value
        for k in np.flatnonzero(reached):
            ids = self.eq_ids[k]
            if data.eq_active[ids].any():
                data.eq_active[ids] = 0
                fired.append(self.names[k])
        return fired

    def fired(self, data: mujoco.MjData) -> list[str]:
        """Names of the rules whose equalities are all off in this state."""
        return [n for n, ids in zip(self.names, self.eq_ids) if not data.eq_active[ids].any()]


def validate_rule(rule: dict, where: str) -> None:
    if not isinstance(rule, dict):
        raise RuntimeRuleError(f"{where}: a runtime rule is a dict, got {type(rule).__name__}")
    kind = rule.get("type")
    if kind not in RULE_TYPES:
        raise RuntimeRuleError(f"{where}: rule type {kind!r} is unknown; expected one of {list(RULE_TYPES)}")
    expected = {"type", "name", "joint", "min_value", "equalities"}
    missing, extra = expected - set(rule), set(rule) - expected
    if missing or extra:
        raise RuntimeRuleError(f"{where}: rule {rule.get('name')!r} has missing fields {sorted(missing)} "
                               f"and unknown fields {sorted(extra)}")
    if not isinstance(rule["equalities"], (list, tuple)) or not rule["equalities"]:
        raise RuntimeRuleError(f"{where}: rule {rule['name']!r} must list at least one equality")
    if not np.isfinite(float(rule["min_value"])):
        raise RuntimeRuleError(f"{where}: rule {rule['name']!r} has a non-finite min_value")


def compile_runtime_rules(model: mujoco.MjModel, rules_by_object: dict[str, list[dict]]) -> CompiledRules:
    names, adrs, values, eqs = [], [], [], []
    for obj, rules in rules_by_object.items():
        for i, rule in enumerate(rules):
            where = f"object {obj!r} runtime_rules[{i}]"
            validate_rule(rule, where)
            try:
                jid = model.joint(rule["joint"]).id
            except KeyError:
                raise RuntimeRuleError(f"{where}: joint {rule['joint']!r} is not in the model") from None
            if int(model.jnt_type[jid]) not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
                raise RuntimeRuleError(f"{where}: joint {rule['joint']!r} is not a hinge or slide")
            ids = []
            for eq in rule["equalities"]:
                try:
                    ids.append(model.equality(eq).id)
                except KeyError:
                    raise RuntimeRuleError(f"{where}: equality {eq!r} is not in the model") from None
            names.append(str(rule["name"]))
            adrs.append(int(model.jnt_qposadr[jid]))
            values.append(float(rule["min_value"]))
            eqs.append(np.array(ids, dtype=int))
    return CompiledRules(tuple(names), np.array(adrs, dtype=int), np.array(values, float), tuple(eqs))


def rules_of(objects: dict) -> dict[str, list[dict]]:
    """{object name: its runtime_rules} from a name -> ObjectXml mapping (Scene.objects)."""
    return {name: list(o.runtime_rules) for name, o in objects.items()}


def scene_rules(scene) -> CompiledRules:
    """The scene's compiled rules, built on first use and cached on the Scene object."""
    compiled = scene.__dict__.get(_CACHE_ATTR)
    if compiled is None:
        compiled = compile_runtime_rules(scene.model, rules_of(scene.objects))
        scene.__dict__[_CACHE_ATTR] = compiled
    return compiled


def apply_runtime_rules(scene, data: mujoco.MjData) -> list[str]:
    """Apply the scene's runtime rules to data; returns the names of the rules that fired now."""
    return scene_rules(scene).apply(data)
