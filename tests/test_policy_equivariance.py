"""SIM(3) equivariance of the BiDP / EquiBot encoder and of the whole policy: rotate, translate and
scale the cloud (and the proprioception with it) and the features and predicted keyposes
transform accordingly, to numerical tolerance. The encoder is checked under any rotation, with the
up vector rotated too; the policy keeps up at the table normal, so it is checked under rotations
about it (the tabletop's symmetry). The frame is also stable: clouds of objects moved a little get
frames turned a little (the frozen random-VN frame is not, and the check catches it). DP3 is the
control: it is not equivariant, and the same check catches that."""
import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from dataset_fixtures import small_config, toy_async, write_store
from yoto_pipeline.dataset.reader import PolicyDataset, open_store
from yoto_pipeline.policy.actions import actions_to_features
from yoto_pipeline.policy.blocks.pointnet import EquivariantCode, SIM3Encoder, object_frame, workcell_frame
from yoto_pipeline.policy.config import PolicyConfig
from yoto_pipeline.policy.factory import make_policy, method_config
from yoto_pipeline.policy.inference import LoadedPolicy
from yoto_pipeline.policy.rotations import random_rotation
from yoto_pipeline.spec.models import TrainingProfile

PROFILE = TrainingProfile(epochs=1, batch_size=4, num_points=64)


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    return open_store(write_store(tmp_path_factory.mktemp("eq") / "s.zarr", toy_async(), rollouts=3,
                                  multiplier=1, num_points=64, dense_horizon=16))


def _similarity(seed, dtype, about_up: bool = False):
    """A random similarity; about_up: its rotation is about the world z (the policy's up)."""
    rng = np.random.default_rng(seed)
    if about_up:
        Q = torch.tensor(Rotation.from_euler("z", rng.uniform(-np.pi, np.pi)).as_matrix(), dtype=dtype)
    else:
        Q = torch.tensor(random_rotation(rng), dtype=dtype)
    lam = float(rng.uniform(0.5, 2.0))
    t = torch.tensor(rng.uniform(-1, 1, 3), dtype=dtype)
    return Q, lam, t


def _move_state(state, Q, lam, t):
    st = state.clone().reshape(state.shape[0], 2, 13)
    st[..., 0:3] = st[..., 0:3] @ Q.T * lam + t
    st[..., 3:6] = st[..., 3:6] @ Q.T
    st[..., 6:9] = st[..., 6:9] @ Q.T
    return st.reshape(state.shape)      # gravity in the TCP frame and opening are invariant


def _move_feats(f, Q, lam, t):
    out = f.clone()
    out[..., 0:3] = f[..., 0:3] @ Q.T * lam + t
    out[..., 3:6] = f[..., 3:6] @ Q.T
    out[..., 6:9] = f[..., 6:9] @ Q.T
    return out


@pytest.mark.parametrize("dtype,tol", [(torch.float64, 1e-10), (torch.float32, 2e-5)])
@pytest.mark.parametrize("knn,frame", [(0, "workcell"), (4, "workcell"), (0, "object"), (0, "gravity"),
                                       (4, "gravity"), (0, "frozen"), (4, "learned")])
def test_encoder_is_sim3_equivariant(store, dtype, tol, knn, frame):
    torch.manual_seed(0)
    enc = SIM3Encoder(hidden=16, layers=4, knn=knn, frame=frame).to(dtype)
    pts = torch.from_numpy(store.clouds("object")[:3]).to(dtype)
    Q, lam, t = _similarity(1, dtype)
    up = torch.tensor([0.0, 0.0, 1.0], dtype=dtype)
    # the workcell frame's reference (the arms' TCP baseline) is a direction: it rotates, nothing else
    ref = torch.randn(3, 3, generator=torch.Generator().manual_seed(9)).to(dtype)
    a, b = enc(pts, up, reference=ref), enc(pts @ Q.T * lam + t, Q @ up, reference=ref @ Q.T)
    torch.testing.assert_close(b.center, a.center @ Q.T * lam + t, atol=tol, rtol=0)
    torch.testing.assert_close(b.scale, a.scale * lam, atol=tol, rtol=0)
    torch.testing.assert_close(b.frame, Q @ a.frame, atol=tol, rtol=0)
    torch.testing.assert_close(b.vectors, Q @ a.vectors, atol=tol, rtol=0)       # (B, 3, C) rotate
    torch.testing.assert_close(b.invariant, a.invariant, atol=tol, rtol=0)
    assert a.invariant.abs().max() > 1e-3                                      # not trivially zero
    # a proper frame, and the features do not depend on the order of the points
    torch.testing.assert_close(torch.linalg.det(a.frame), torch.ones(3, dtype=dtype), atol=1e-6, rtol=0)
    perm = torch.randperm(pts.shape[1], generator=torch.Generator().manual_seed(2))
    torch.testing.assert_close(enc(pts[:, perm], up, reference=ref).invariant, a.invariant, atol=tol * 10, rtol=0)


@pytest.mark.parametrize("frame", ["workcell", "object"])
def test_workcell_frame_needs_its_reference(store, frame):
    enc = SIM3Encoder(hidden=8, layers=2, frame=frame)
    with pytest.raises(ValueError, match="reference"):
        enc(torch.from_numpy(store.clouds("object")[:1]))


def _frame_yaw(enc, clouds: np.ndarray) -> np.ndarray:
    ref = torch.tensor([[0.0, 1.0, 0.0]]).expand(len(clouds), 3)   # the arms' baseline, held
    with torch.no_grad():
        R = enc.pose(torch.from_numpy(clouds), reference=ref)[2].numpy()
    return np.degrees(np.arctan2(R[:, 1, 0], R[:, 0, 0]))


@pytest.mark.parametrize("frame,stable", [("gravity", True), ("object", True), ("frozen", False)])
def test_frame_follows_small_object_moves(store, frame, stable):
    """Each object of each cloud moved by up to 2 cm and turned by up to 8 deg about the table normal,
    independently (the quick profile's augmentation): a stable frame turns by about as much."""
    torch.manual_seed(0)
    enc = SIM3Encoder(hidden=16, layers=4, knn=0, frame=frame)
    rng = np.random.default_rng(4)
    clouds, labels = store.clouds("object"), store.array("meta/point_object")
    base, jumps = _frame_yaw(enc, clouds), []
    for _ in range(8):
        moved = clouds.copy()
        for e in range(len(clouds)):
            for o in np.unique(labels[e]):
                sel = labels[e] == o
                c = moved[e, sel].mean(0)
                Rz = Rotation.from_euler("z", rng.uniform(-8, 8), degrees=True).as_matrix()
                moved[e, sel] = (moved[e, sel] - c) @ Rz.T + c + np.r_[rng.uniform(-0.02, 0.02, 2), 0.0]
        d = (_frame_yaw(enc, moved.astype(np.float32)) - base + 180) % 360 - 180
        jumps.append(np.abs(d))
    worst = float(np.max(jumps))
    # measured: gravity 5.7 deg at worst, object 5.1, frozen 34.6 deg
    if stable:
        assert worst < 12.0, worst
    else:
        assert worst > 25.0, worst


def test_object_frame_turns_with_the_cloud_but_never_flips():
    """The object frame follows a yaw of the cloud alone (the arms' baseline held), reads the
    cloud's axis mod 90 deg (a cloud turned by 180 deg gets the same frame: no flips), and keeps the
    workcell's frame for a cloud without a clear horizontal axis."""
    gen = torch.Generator().manual_seed(5)
    box = (torch.rand(1, 400, 3, generator=gen) - 0.5) * torch.tensor([0.30, 0.12, 0.10])
    up, ref = torch.tensor([[0.0, 0.0, 1.0]]), torch.tensor([[0.0, 1.0, 0.0]])

    def yaw(points):
        F = object_frame(points - points.mean(1, keepdim=True), up, ref)
        W = workcell_frame(ref, up)
        return float(np.degrees(float(torch.atan2(F[0, 1, 0], F[0, 0, 0]) - torch.atan2(W[0, 1, 0], W[0, 0, 0]))))

    def turned(points, deg):
        return points @ torch.from_numpy(Rotation.from_euler("z", deg, degrees=True).as_matrix()).float().T

    base = yaw(box)                                                      # the sampled box's own axis
    assert abs(base) < 5.0
    for deg in (-25.0, 15.0, 30.0):
        assert abs(yaw(turned(box, deg)) - base - deg) < 3.0, deg
    assert abs(yaw(turned(box, 180.0 + 15.0)) - yaw(turned(box, 15.0))) < 1e-3
    theta = torch.rand(1, 400, generator=gen) * 2 * np.pi                 # a cylinder seen all round
    round_cloud = torch.stack([0.05 * torch.cos(theta), 0.05 * torch.sin(theta), torch.rand(1, 400, generator=gen)], -1)
    assert abs(yaw(turned(round_cloud, 30.0))) < 4.0


def _policy(store, method):
    cfg = small_config(method_config(method, "quick", PROFILE, 0))
    layout = store.info.action_layout(cfg.actions, cfg.arrangement)
    data = PolicyDataset(store, layout, cfg.observation, cfg.num_points).all()
    feats = torch.from_numpy(actions_to_features(data["action"].numpy()))
    torch.manual_seed(0)
    model = make_policy(cfg, layout)
    if cfg.action_anchor == "object":
        model.set_anchors(layout.step_anchors(store.info.action_anchor))
    model.fit_normalizer(data["points"], data["state"], feats, data["labels"])
    # perturb every weight away from its initialization so the check is not on a near-constant net
    with torch.no_grad():
        for p in model.parameters():
            p.add_(0.05 * torch.randn(p.shape, generator=torch.Generator().manual_seed(p.numel())))
    return model.eval(), cfg, layout, data


@pytest.mark.parametrize("method", ["bidp", "equibot"])
def test_policy_predictions_transform_with_the_cloud(store, method):
    model, cfg, layout, data = _policy(store, method)
    pts, st, lab = data["points"][:2], data["state"][:2], data["labels"][:2]
    Q, lam, t = _similarity(3, torch.float32, about_up=True)
    out = model.predict(pts, st, torch.Generator().manual_seed(5), lab)
    moved = model.predict(pts @ Q.T * lam + t, _move_state(st, Q, lam, t), torch.Generator().manual_seed(5), lab)
    expect = _move_feats(out, Q, lam, t)
    torch.testing.assert_close(moved[..., :3], expect[..., :3], atol=2e-5 * lam, rtol=0)
    torch.testing.assert_close(moved[..., 3:], expect[..., 3:], atol=1e-4, rtol=0)
    assert out[..., :3].std(dim=1).mean() > 1e-3          # the prediction is not a constant


def test_loaded_policy_plan_is_equivariant(store):
    """Through LoadedPolicy.plan with its TorchScript traces (what evaluation runs), which must also
    agree with the eager network."""
    model, cfg, layout, data = _policy(store, "bidp")
    policy = LoadedPolicy(model, cfg, layout, {"dataset": {"version": "x"}}, trace=True)
    assert policy.traced
    cloud, state = store.clouds("object")[1], store.initial_state()[1]
    labels = store.array("meta/point_object")[1]
    Q, lam, t = _similarity(7, torch.float64, about_up=True)
    Qn, tn = Q.numpy(), t.numpy()
    a = policy.plan(cloud, state, seed=3, labels=labels)
    st = _move_state(torch.from_numpy(state[None].astype(np.float64)), Q, lam, t)[0].numpy()
    b = policy.plan(cloud @ Qn.T * lam + tn, st, seed=3, labels=labels)
    np.testing.assert_allclose(b.paired[..., :3], a.paired[..., :3] @ Qn.T * lam + tn, atol=1e-4)
    Ra = Rotation.from_rotvec(a.paired[..., 3:6].reshape(-1, 3)).as_matrix()
    Rb = Rotation.from_rotvec(b.paired[..., 3:6].reshape(-1, 3)).as_matrix()
    np.testing.assert_allclose(Rb, Qn @ Ra, atol=1e-4)
    np.testing.assert_array_equal(b.paired[..., 6], a.paired[..., 6])
    model.head._traced = None                      # back to eager execution
    model.__dict__.pop("_traced_encoder")
    eager = policy.plan(cloud, state, seed=3, labels=labels)
    np.testing.assert_allclose(eager.sequence, a.sequence, atol=1e-5)


def test_dp3_is_not_equivariant(store):
    model, cfg, layout, data = _policy(store, "dp3")
    pts, st = data["points"][:2], data["state"][:2]
    Q, lam, t = _similarity(3, torch.float32, about_up=True)
    out = model.predict(pts, st, torch.Generator().manual_seed(5))
    moved = model.predict(pts @ Q.T * lam + t, _move_state(st, Q, lam, t), torch.Generator().manual_seed(5))
    assert (moved[..., :3] - _move_feats(out, Q, lam, t)[..., :3]).abs().max() > 1e-2


def _code(pts: torch.Tensor, seed: int = 0) -> EquivariantCode:
    """An encoder output with the clouds' centroids and a random frame (the anchors depend on no more)."""
    frames = torch.as_tensor(Rotation.random(len(pts), random_state=seed).as_matrix(), dtype=pts.dtype)
    return EquivariantCode(pts.mean(dim=1), torch.ones(len(pts), dtype=pts.dtype), frames, None, None)


def test_object_anchored_positions_are_measured_from_their_objects_points(store):
    """BiDP's anchors at "bounds": a step tied to object o is measured from the middle of o's points'
    box in the policy's frame (2nd to 98th percentile, as numpy's), a step of an arm still at home
    (anchor -1) or of an object with no point in the cloud from the cloud's centroid."""
    model, cfg, layout, data = _policy(store, "bidp")
    assert cfg.action_anchor == "object" and cfg.object_anchor_point == "top" and model.needs_labels
    model.config = cfg.model_copy(update={"object_anchor_point": "bounds"})
    assert set(model.step_anchor.flatten().tolist()) == {0, 1}  # toy_async: L the cabinet, R the item
    anchors = model.step_anchor.clone()
    anchors[0, 0] = -1                                            # as if the first step were the world's
    model.set_anchors(anchors)
    pts, lab = data["points"][:2], data["labels"][:2]
    code = _code(pts)
    centres = model._centres(pts, lab, code)
    for s, g in np.ndindex(*anchors.shape):
        o = int(anchors[s, g])
        for b in range(2):
            if o < 0:
                want = pts[b].mean(0)
            else:
                R, c = code.frame[b].double().numpy(), code.center[b].double().numpy()
                local = (pts[b][lab[b] == o].double().numpy() - c) @ R
                want = torch.as_tensor(R @ (np.percentile(local, 2, 0) + np.percentile(local, 98, 0)) / 2 + c,
                                       dtype=pts.dtype)
            torch.testing.assert_close(centres[b, s, g], want)
    gone = torch.where(lab == 1, torch.zeros_like(lab), lab)     # the item not seen at all
    centres = model._centres(pts, gone, code)
    s, g = (int(v) for v in torch.nonzero(anchors == 1)[0])
    torch.testing.assert_close(centres[:, s, g], pts.mean(dim=1))


def test_centroid_anchors_of_older_checkpoints(store):
    """A stored config without object_anchor_point is one from before it: its anchors are the object
    points' centroids, which is what its weights were trained with."""
    model, cfg, layout, data = _policy(store, "bidp")
    stored = cfg.to_json_dict()
    stored.pop("object_anchor_point")
    old = PolicyConfig.from_stored(stored)
    assert old.object_anchor_point == "centroid" and PolicyConfig.from_stored(cfg.to_json_dict()) == cfg
    model.config = old
    pts, lab = data["points"][:2], data["labels"][:2]
    centres = model._centres(pts, lab, _code(pts))
    s, g = (int(v) for v in torch.nonzero(model.step_anchor == 1)[0])
    for b in range(2):
        torch.testing.assert_close(centres[b, s, g], pts[b][lab[b] == 1].mean(0))


def test_top_anchors_sit_on_the_objects_top(store):
    """object_anchor_point "top": across, the middle of the object's box in the policy's frame; along
    the frame's up axis (its third), the box's top (98th percentile), where a camera above the table
    sees every placement of an object. Needs a frame with an up axis."""
    model, cfg, layout, data = _policy(store, "bidp")
    assert cfg.object_anchor_point == "top"   # BiDP's default
    pts, lab = data["points"][:2], data["labels"][:2]
    code = _code(pts, seed=4)
    centres = model._centres(pts, lab, code)
    s, g = (int(v) for v in torch.nonzero(model.step_anchor == 1)[0])
    for b in range(2):
        R, c = code.frame[b].double().numpy(), code.center[b].double().numpy()
        local = (pts[b][lab[b] == 1].double().numpy() - c) @ R
        lo, hi = np.percentile(local, 2, 0), np.percentile(local, 98, 0)
        want = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, hi[2]])
        torch.testing.assert_close(centres[b, s, g], torch.as_tensor(R @ want + c, dtype=pts.dtype))
    with pytest.raises(ValueError, match="third axis is up"):
        PolicyConfig.model_validate({**cfg.to_json_dict(), "encoder": {**cfg.encoder.model_dump(), "frame": "learned"}})
    # only object anchors read it: a cloud-anchored policy's weights (its digest) do not depend on it
    cloud = cfg.model_copy(update={"action_anchor": "cloud"})
    assert cloud.digest() == cloud.model_copy(update={"object_anchor_point": "bounds"}).digest()
    assert cfg.digest() != cfg.model_copy(update={"object_anchor_point": "bounds"}).digest()
