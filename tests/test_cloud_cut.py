"""Training-time visibility cuts (policy/cloud_cut.py, PolicyConfig.cloud_cut): the sampling order's
prefix is the policy's usual sample, a cut takes out the points beyond one plane and keeps labels with
their points, a store with no spare points is refilled from what is left, and training with cuts is
deterministic and leaves the digests of configs without them as they were."""
from pathlib import Path

import numpy as np
import pytest
import torch

from dataset_fixtures import ToyTask, small_config, write_dataset_dir
from yoto_pipeline.policy import train
from yoto_pipeline.policy.checkpoint import read_checkpoint
from yoto_pipeline.policy.cloud_cut import cut_and_sample, in_sampling_order
from yoto_pipeline.policy.factory import method_config
from yoto_pipeline.policy.sampling import subsample
from yoto_pipeline.spec.loader import load_task
from yoto_pipeline.spec.models import TrainingProfile

REPO = Path(__file__).resolve().parents[1]


def _clouds(n=6, p=96, seed=0):
    rs = np.random.default_rng(seed)
    return rs.normal(size=(n, p, 3)).astype(np.float32), rs.integers(0, 3, (n, p))


def test_the_sampling_order_starts_with_the_usual_sample():
    pts, lab = _clouds()
    ordered, ordered_lab = in_sampling_order(pts, lab)
    for count in (32, 95):
        ref, ref_lab = subsample(pts, count, labels=lab)
        assert np.array_equal(ordered[:, :count].numpy(), ref)
        assert np.array_equal(ordered_lab[:, :count].numpy(), ref_lab)
    # a permutation of every cloud, labels carried along
    for i in range(len(pts)):
        src = {tuple(q): l for q, l in zip(pts[i].tolist(), lab[i].tolist())}
        assert sorted(src) == sorted(map(tuple, ordered[i].tolist()))
        assert all(src[tuple(q)] == l for q, l in zip(ordered[i].tolist(), ordered_lab[i].tolist()))
    # no cut: the usual sample itself
    same, _ = cut_and_sample(ordered, ordered_lab, 32, 0.0, torch.Generator().manual_seed(0))
    assert torch.equal(same, ordered[:, :32])


def test_a_cut_removes_the_points_beyond_one_plane():
    n, p, count, most = 48, 120, 40, 0.5
    pts, _ = _clouds(n=n, p=p, seed=1)
    lab = np.tile(np.arange(p), (n, 1))                         # a point's label is its index
    ordered, ordered_lab = in_sampling_order(pts, lab)
    got, got_lab = cut_and_sample(ordered, ordered_lab, count, most, torch.Generator().manual_seed(3))
    # the plane and the fraction, drawn as the module draws them
    g = torch.Generator().manual_seed(3)
    d = torch.randn(n, 3, generator=g, dtype=torch.float64).numpy()
    frac = (torch.rand(n, generator=g, dtype=torch.float64) * most).numpy()
    cuts = []
    for i in range(n):
        d_i = d[i] / np.linalg.norm(d[i])
        n_cut = int(np.floor(frac[i] * p))
        along = pts[i].astype(np.float64) @ d_i
        kept = set(np.argsort(-along)[n_cut:].tolist())
        expect = [int(j) for j in ordered_lab[i].tolist() if int(j) in kept][:count]
        assert got_lab[i].tolist() == expect                    # the first kept points in sampling order
        assert np.array_equal(got[i].numpy(), pts[i][expect])   # labels stay with their points
        cuts.append(n_cut)
    assert min(cuts) < 10 and max(cuts) > 40                    # fractions spread over [0, 0.5)
    again, _ = cut_and_sample(ordered, ordered_lab, count, most, torch.Generator().manual_seed(3))
    assert torch.equal(got, again)


def test_a_store_without_spare_points_is_refilled_from_what_is_left():
    pts, lab = _clouds(n=32, p=64)
    ordered, ordered_lab = in_sampling_order(pts, lab)
    got, got_lab = cut_and_sample(ordered, ordered_lab, 64, 0.3, torch.Generator().manual_seed(0))
    assert got.shape == (32, 64, 3) and got_lab.shape == (32, 64)
    distinct = [len(np.unique(got[i].numpy(), axis=0)) for i in range(32)]
    assert min(distinct) < 64 and max(distinct) == 64           # some clouds cut, some (nearly) not
    assert min(distinct) > 64 * 0.7 - 1                          # at most 30% taken out


@pytest.fixture(scope="module")
def drawer():
    return load_task(REPO / "task_specs" / "pull_drawer.yaml")


def test_training_with_cuts_is_deterministic_and_other_digests_unchanged(drawer, tmp_path):
    data = write_dataset_dir(tmp_path / "data", ToyTask.from_spec(drawer.spec), rollouts=4, multiplier=1,
                             num_points=64, dense_horizon=16)
    base = small_config(method_config("bidp", "quick", TrainingProfile(epochs=2, batch_size=4, num_points=48,
                                                                       learning_rate=1e-3), 0))
    cut = base.with_updates(cloud_cut=0.25)
    assert cut.digest() != base.digest()
    # the digest of a config without cuts is computed as before the field existed
    assert "cloud_cut" not in base.to_json_dict() or base.cloud_cut == 0.0
    stored = base.to_json_dict()
    stored.pop("cloud_cut")
    assert type(base).from_stored(stored).digest() == base.digest()

    a = train(data, drawer, cut, "quick", tmp_path / "a", resume=False)
    b = train(data, drawer, cut, "quick", tmp_path / "b", resume=False)
    plain = train(data, drawer, base, "quick", tmp_path / "c", resume=False)
    la, lb = (read_checkpoint(tmp_path / d)["losses"].tolist() for d in "ab")
    assert a.complete and la == lb
    assert la != read_checkpoint(tmp_path / "c")["losses"].tolist()
    assert plain.fingerprint != a.fingerprint
