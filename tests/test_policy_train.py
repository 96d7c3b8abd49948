"""Training: a small BiDP overfits a handful of demonstrations; training is deterministic given the
seed and resumable; outputs (checkpoint + JSON + loss PNG) and the loaded policy's plan; every
Table III switch and baseline builds from the same store; configs follow the spec's profiles."""
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from dataset_fixtures import ToyTask, small_config, write_dataset_dir, write_store
from yoto_pipeline.dataset.layout import AUGMENTED_STORE, PLAIN_STORE
from yoto_pipeline.policy import PolicyError, load_policy, train
from yoto_pipeline.policy.checkpoint import read_checkpoint
from yoto_pipeline.policy.factory import METHODS, method_config
from yoto_pipeline.policy.train import build_policy, prepare_data, resolve_config
from yoto_pipeline.spec.loader import load_task
from yoto_pipeline.spec.models import TrainingProfile

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def drawer():
    return load_task(REPO / "task_specs" / "pull_drawer.yaml")


@pytest.fixture(scope="module")
def lid():
    return load_task(REPO / "task_specs" / "uncover_lid.yaml")


@pytest.fixture(scope="module")
def drawer_data(drawer, tmp_path_factory):
    return write_dataset_dir(tmp_path_factory.mktemp("drawer"), ToyTask.from_spec(drawer.spec),
                             rollouts=4, multiplier=1, num_points=48, dense_horizon=16)


def _tiny(method, epochs=2, batch=4, **kw):
    cfg = method_config(method, "quick", TrainingProfile(epochs=epochs, batch_size=batch, num_points=48,
                                                         learning_rate=1e-3), 0)
    return small_config(cfg, **{"optim.noise_draws": 2, **kw})


@pytest.mark.slow
def test_small_bidp_overfits_a_handful_of_demonstrations(drawer, tmp_path):
    """Six demonstrations (two rollouts, two transforms each: objects moved up to 6 cm and turned up to
    30 deg independently), 300 steps: every keypose within a few millimetres of its demonstration."""
    folder = tmp_path / "data"
    folder.mkdir()
    write_store(folder / AUGMENTED_STORE, ToyTask.from_spec(drawer.spec), rollouts=2, multiplier=2,
                num_points=64, translation_m=0.06, yaw_deg=30)
    cfg = method_config("bidp", "quick", TrainingProfile(epochs=300, batch_size=6, num_points=64,
                                                         learning_rate=1e-3), 0)
    cfg = small_config(cfg, **{"encoder.hidden": 32, "optim.noise_draws": 4, "optim.warmup_steps": 20,
                               "exclude_held_out": False})
    summary = train(folder, drawer, cfg, "quick", tmp_path / "out", resume=False)
    assert summary.complete and summary.step == 300 and summary.episodes == 6
    policy = load_policy(tmp_path / "out", trace=False)
    data = prepare_data(folder, drawer.spec, cfg)
    errors, grips = [], []
    for e in data.episodes:
        plan = policy.plan(data.store.clouds("object")[e], data.store.initial_state()[e],
                           labels=data.store.array("meta/point_object")[e])
        truth = data.store.keyposes()[e]
        errors.append(np.linalg.norm(plan.paired[..., :3] - truth[..., :3], axis=-1))
        grips.append(plan.paired[..., 6] == truth[..., 6])
    errors = np.asarray(errors)
    spread = np.linalg.norm(data.store.keyposes()[..., :3] - data.store.keyposes()[..., :3].mean(0), axis=-1).mean()
    assert spread > 0.03                     # the demonstrations do differ by centimetres
    assert errors.mean() < 0.006, errors.round(3)
    assert errors.max() < 0.025, errors.round(3)
    assert np.all(grips)


def _weights(out):
    return read_checkpoint(out)["model"]


def test_training_is_deterministic_and_resumable(drawer, drawer_data, tmp_path):
    cfg = _tiny("bidp", epochs=3)            # 8 episodes (none held out here), batch 4: 6 steps
    a = train(drawer_data, drawer, cfg, "quick", tmp_path / "a", resume=False)
    train(drawer_data, drawer, cfg, "quick", tmp_path / "b", resume=False)
    assert a.complete and a.total_steps == a.step
    wa, wb = _weights(tmp_path / "a"), _weights(tmp_path / "b")
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
    assert read_checkpoint(tmp_path / "a")["losses"].tolist() == read_checkpoint(tmp_path / "b")["losses"].tolist()

    part = train(drawer_data, drawer, cfg, "quick", tmp_path / "c", resume=False, step_budget=a.step // 2)
    assert not part.complete and part.step == a.step // 2
    assert read_checkpoint(tmp_path / "c")["optimizer"] is not None
    done = train(drawer_data, drawer, cfg, "quick", tmp_path / "c", resume=True)
    assert done.complete and done.resumed_from == (a.step // 2,)
    wc = _weights(tmp_path / "c")
    assert all(torch.equal(wa[k], wc[k]) for k in wa)

    # a finished run is reused as it is; a changed config starts over
    again = train(drawer_data, drawer, cfg, "quick", tmp_path / "c", resume=True)
    assert again.checkpoint_sha256 == done.checkpoint_sha256 and again.train_seconds == done.train_seconds
    other = train(drawer_data, drawer, cfg.with_updates(seed=1), "quick", tmp_path / "c", resume=True)
    assert other.resumed_from == () and other.fingerprint != done.fingerprint
    assert any(not torch.equal(wa[k], _weights(tmp_path / "c")[k]) for k in wa)


def test_outputs_record_config_and_dataset_and_plan_shapes(drawer, lid, drawer_data, tmp_path):
    cfg = _tiny("bidp", epochs=1)
    s = train(drawer_data, drawer, cfg, "quick", tmp_path / "bidp", resume=False)
    meta = json.loads((tmp_path / "bidp" / "policy.json").read_text())
    store = json.loads((drawer_data / AUGMENTED_STORE / ".zattrs").read_text())
    assert meta["dataset_version"] == store["dataset_version"] == s.dataset_version
    assert meta["config"]["method"] == "bidp" and meta["config"]["observation"] == "object"
    assert meta["store"].endswith(AUGMENTED_STORE) and meta["checkpoint_bytes"] == s.checkpoint_bytes
    assert (tmp_path / "bidp" / "loss.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    ckpt = read_checkpoint(tmp_path / "bidp")
    assert ckpt["dataset"]["version"] == s.dataset_version and ckpt["complete"] and ckpt["optimizer"] is None

    policy = load_policy(tmp_path / "bidp", trace=False)
    st = prepare_data(drawer_data, drawer.spec, cfg).store
    K = st.info.keyframe_count
    labels = st.array("meta/point_object")[0]
    plan = policy.plan(st.clouds("object")[0], st.initial_state()[0], labels=labels)
    assert plan.paired.shape == (K, 2, 7) and plan.sequence.shape == (K, 1, 7)
    assert set(np.unique(plan.paired[..., 6])) <= {0.0, 1.0}
    mask = st.info.motion_mask
    assert plan.per_arm["L"].keyframes == tuple(k for k, m in enumerate(mask) if m[0])
    assert plan.per_arm["R"].actions.shape == (sum(m[1] for m in mask), 7)
    with pytest.raises(PolicyError, match="state must be"):
        policy.plan(st.clouds("object")[0], np.zeros(13), labels=labels)
    with pytest.raises(PolicyError, match="needs at least 48"):
        policy.plan(st.clouds("object")[0][:10], st.initial_state()[0], labels=labels[:10])
    # BiDP measures its positions from the objects' points: it needs to know which points are which
    with pytest.raises(PolicyError, match="needs labels"):
        policy.plan(st.clouds("object")[0], st.initial_state()[0])
    with pytest.raises(PolicyError, match="one object index per point"):
        policy.plan(st.clouds("object")[0], st.initial_state()[0], labels=labels[:5])

    # synchronous task: 2K single-arm actions, alternating arms
    lid_data = write_dataset_dir(tmp_path / "lid", ToyTask.from_spec(lid.spec), rollouts=3, multiplier=1,
                                 num_points=48, dense_horizon=16)
    train(lid_data, lid, _tiny("bidp", epochs=1), "quick", tmp_path / "lid_out", resume=False)
    lp = load_policy(tmp_path / "lid_out", trace=False)
    ls = prepare_data(lid_data, lid.spec, lp.config).store
    plan = lp.plan(ls.clouds("object")[0], ls.initial_state()[0], labels=ls.array("meta/point_object")[0])
    K = ls.info.keyframe_count
    assert plan.sequence.shape == (2 * K, 1, 7) and plan.paired.shape == (K, 2, 7)
    assert plan.per_arm["L"].keyframes == tuple(range(K))

    # dense baseline: a trajectory of H paired steps from the scene cloud
    train(drawer_data, drawer, _tiny("dp3", epochs=1), "quick", tmp_path / "dp3", resume=False)
    dp = load_policy(tmp_path / "dp3", trace=False)
    assert dp.observation == "scene"
    plan = dp.plan(st.clouds("scene")[0], st.initial_state()[0])
    assert plan.kind == "dense" and plan.paired.shape == (16, 2, 7)


@pytest.mark.parametrize("method", sorted(METHODS))
def test_every_method_and_table3_switch_trains_from_the_same_folder(drawer, drawer_data, method):
    cfg = _tiny(method)
    data = prepare_data(drawer_data, drawer.spec, cfg)
    assert data.store.path.name == (AUGMENTED_STORE if cfg.augmented else PLAIN_STORE)
    assert data.layout.kind == cfg.actions and data.layout.arrangement == cfg.arrangement
    assert data.points.shape[1:] == (48, 3)
    model = build_policy(cfg, data.layout, data, drawer.spec.name)
    loss = model.compute_loss(data.points[:3], data.state[:3], data.feats[:3], torch.Generator().manual_seed(0),
                              data.labels[:3])
    loss.backward()
    assert torch.isfinite(loss) and loss > 0
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in model.encoder.parameters())


def test_table3_rows_are_switch_settings():
    from yoto_pipeline.policy.bidp.configuration_bidp import TABLE3
    prof = TrainingProfile(epochs=1, batch_size=2, num_points=32)
    rows = {r: method_config("bidp" if r == 7 else f"bidp_table3_id{r}", "quick", prof) for r in TABLE3}
    assert (rows[1].observation, rows[1].actions, rows[1].arrangement, rows[1].augmented) == \
        ("scene", "dense", "paired", False)
    assert (rows[7].observation, rows[7].actions, rows[7].arrangement, rows[7].augmented) == \
        ("object", "keyframes", "reorganized", True)
    # the rows differ from BiDP in the switches only
    strip = lambda c: c.model_dump(exclude={"method", "observation", "actions", "arrangement", "augmented",  # noqa: E731
                                            "action_anchor"})
    assert all(strip(c) == strip(rows[7]) for c in rows.values())
    # positions measured from the moving object where the labelled object cloud and keyposes allow
    assert all(c.action_anchor == ("object" if (c.observation, c.actions) == ("object", "keyframes") else "cloud")
               for c in rows.values())
    eq, dp3 = method_config("equibot", "quick", prof), method_config("dp3", "quick", prof)
    assert (eq.observation, eq.arrangement, eq.encoder.kind) == ("scene", "paired", "sim3_vn")
    assert (dp3.observation, dp3.actions, dp3.encoder.kind) == ("scene", "dense", "mlp")
    with pytest.raises(ValueError, match="reorganized"):
        rows[7].with_updates(actions="dense")


def test_profiles_come_from_the_task_spec(drawer):
    spec = drawer.spec
    quick, paper = resolve_config(spec, "bidp", "quick"), resolve_config(spec, "bidp", "paper")
    q, p = spec.training.profiles["quick"], spec.training.profiles["paper"]
    assert (quick.optim.epochs, quick.optim.batch_size, quick.num_points) == (q.epochs, q.batch_size, q.num_points)
    assert (paper.optim.epochs, paper.optim.batch_size, paper.num_points) == (p.epochs, 64, p.num_points)
    assert paper.encoder.hidden == 128 and tuple(paper.unet.down_dims) == (256, 512, 1024)
    assert paper.diffusion.inference_steps == 8 and quick.seed == spec.training.seed
    with pytest.raises(PolicyError, match="no 'fast'"):
        resolve_config(spec, "bidp", "fast")
    with pytest.raises(PolicyError, match="unknown method"):
        resolve_config(spec, "act", "quick")


def test_task_file_overrides_set_config_fields_per_method(drawer):
    training = drawer.spec.training.model_copy(update={"overrides": {
        "bidp": {"encoder.frame": "object", "optim.epochs": 7}, "bidp_x5": {"optim.epochs": 9}}})
    spec = drawer.spec.model_copy(update={"training": training})
    bidp, x5, dp3 = (resolve_config(spec, m, "quick") for m in ("bidp", "bidp_x5", "dp3"))
    assert (bidp.encoder.frame, bidp.optim.epochs) == ("object", 7)
    assert (x5.encoder.frame, x5.optim.epochs, x5.transforms_per_rollout) == ("object", 9, 5)  # bidp's, then its own
    assert dp3 == resolve_config(drawer.spec, "dp3", "quick")
    for bad, match in (({"encoder.frme": "object"}, "overrides.bidp.encoder.frme"),
                       ({"encoder.frame": "sideways"}, "overrides.bidp.encoder.frame")):
        wrong = drawer.spec.model_copy(update={"training": training.model_copy(update={"overrides": {"bidp": bad}})})
        with pytest.raises(PolicyError, match=match):
            resolve_config(wrong, "bidp", "quick")
    with pytest.raises(ValueError, match="does not list"):
        type(training).model_validate({**training.model_dump(), "overrides": {"act": {"seed": 1}}})


def test_store_of_another_task_is_rejected(lid, drawer_data, tmp_path):
    with pytest.raises(PolicyError, match="not 'uncover_lid'"):
        train(drawer_data, lid, _tiny("bidp"), "quick", tmp_path / "x")


def test_scale_study_methods_select_transforms_per_rollout(drawer, tmp_path):
    """<method>_x<N> (Fig. 6): the first N transforms of every rollout of the augmented store; _x0 the plain
    store; more transforms than the store holds is a clear error."""
    folder = write_dataset_dir(tmp_path / "d", ToyTask.from_spec(drawer.spec), rollouts=3, multiplier=4,
                               num_points=48, dense_horizon=16)
    full = prepare_data(folder, drawer.spec, _tiny("bidp", exclude_held_out=False))
    x2 = prepare_data(folder, drawer.spec, _tiny("bidp_x2", exclude_held_out=False))
    x0 = prepare_data(folder, drawer.spec, _tiny("bidp_x0", exclude_held_out=False))
    src = full.store.array("meta/source_rollout")
    assert len(full) == 3 * 5 and len(x2) == 3 * 2 and len(x0) == 3
    assert sorted(np.bincount(src[x2.episodes]).tolist()) == [2, 2, 2]
    # within each rollout the first transforms by store order
    for r in range(3):
        np.testing.assert_array_equal(x2.episodes[src[x2.episodes] == r], np.flatnonzero(src == r)[:2])
    assert x0.store.path.name == PLAIN_STORE and not x0.store.info.augmented
    assert _tiny("bidp_x2").method == "bidp_x2" and _tiny("bidp_x2").transforms_per_rollout == 2
    with pytest.raises(PolicyError, match="x4"):
        prepare_data(folder, drawer.spec, _tiny("bidp_x7"))
    with pytest.raises(PolicyError, match="plain store"):
        _tiny("bidp_table3_id5_x5")
    with pytest.raises(PolicyError, match="unknown method"):
        _tiny("nope_x5")


def test_checkpoints_from_before_object_anchors_still_load(drawer, drawer_data):
    cfg = _tiny("bidp", action_anchor="cloud")
    data = prepare_data(drawer_data, drawer.spec, cfg)
    model = build_policy(cfg, data.layout, data, drawer.spec.name)
    old = {k: v for k, v in model.state_dict().items() if k != "step_anchor"}
    fresh = build_policy(cfg, data.layout, None, drawer.spec.name)
    fresh.load_state_dict(old)
    assert (fresh.step_anchor == -1).all()
    anchored = build_policy(_tiny("bidp"), data.layout, None, drawer.spec.name)
    with pytest.raises(RuntimeError, match="step_anchor"):
        anchored.load_state_dict({k: v for k, v in build_policy(_tiny("bidp"), data.layout, data, drawer.spec.name)
                                  .state_dict().items() if k != "step_anchor"})
