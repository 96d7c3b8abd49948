"""Training datasets on object storage through an fsspec URL (issue: Dagster operations, point 6), against
a real S3 API: moto's server on 127.0.0.1, reached by s3fs exactly as a bucket on AWS, MinIO or Ceph
would be. The stores are published content-addressed with a LATEST.json pointer written last; training
reads them from the bucket, also from the checkpoint asset of a run that has no local dataset."""
import os
import shutil
import socket
import subprocess
import sys
import time

import dagster as dg
import fsspec
import numpy as np
import pytest
import torch

from dataset_fixtures import ToyTask, write_dataset_dir
from test_dagster_defs import _specs_folder
from test_policy_train import _tiny, _weights
from yoto_pipeline.dataset import remote
from yoto_pipeline.dataset.layout import AUGMENTED_STORE, PLAIN_STORE
from yoto_pipeline.dataset.reader import DatasetError, open_store, resolve_store
from yoto_pipeline.policy import train
from yoto_pipeline.spec.loader import load_task

pytest.importorskip("s3fs")
pytest.importorskip("moto")

BUCKET_URL = "s3://yoto-test/datasets"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def s3():
    port = _free_port()
    server = subprocess.Popen([sys.executable, "-m", "moto.server", "-H", "127.0.0.1", "-p", str(port)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    saved_env = {k: os.environ.get(k) for k in ("AWS_ACCESS_KEY_ID", "AWS_SECRET_ACCESS_KEY", "AWS_DEFAULT_REGION")}
    os.environ.update(AWS_ACCESS_KEY_ID="test", AWS_SECRET_ACCESS_KEY="test", AWS_DEFAULT_REGION="us-east-1")
    # what FSSPEC_S3_ENDPOINT_URL sets for a process started with it
    saved_conf = fsspec.config.conf.get("s3")
    fsspec.config.conf["s3"] = {"endpoint_url": f"http://127.0.0.1:{port}"}
    try:
        deadline = time.monotonic() + 30
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), 0.2).close()
                break
            except OSError:
                if time.monotonic() > deadline or server.poll() is not None:
                    raise RuntimeError("moto server did not start")
                time.sleep(0.1)
        yield BUCKET_URL
    finally:
        server.terminate()
        server.wait(10)
        fsspec.config.conf.pop("s3", None)
        if saved_conf is not None:
            fsspec.config.conf["s3"] = saved_conf
        for k, v in saved_env.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


@pytest.fixture(scope="module")
def drawer():
    return load_task(os.path.join(os.path.dirname(__file__), "..", "task_specs", "pull_drawer.yaml"))


def _dataset(folder, drawer, rollouts: int):
    return write_dataset_dir(folder, ToyTask.from_spec(drawer.spec), rollouts=rollouts, multiplier=1,
                             num_points=48, dense_horizon=16)


def test_publish_then_train_from_the_bucket(s3, drawer, tmp_path):
    local = _dataset(tmp_path / "local", drawer, rollouts=4)
    pub = remote.publish(local, s3, "pull_drawer")
    want = open_store(local / AUGMENTED_STORE).info.dataset_version
    assert pub.dataset_version == want
    assert pub.stores[AUGMENTED_STORE] == f"{s3}/pull_drawer/{want}/{AUGMENTED_STORE}"
    assert remote.latest(f"{s3}/pull_drawer") == pub

    task_url = f"{s3}/pull_drawer"
    for augmented, name in ((True, AUGMENTED_STORE), (False, PLAIN_STORE)):
        url = resolve_store(task_url, augmented)
        assert url == pub.stores[name]
        there, here = open_store(url), open_store(local / name)
        assert there.info.num_episodes == here.info.num_episodes
        for key in ("data/action", "data/state", "meta/point_cloud", "meta/episode_ends"):
            assert np.array_equal(there.array(key), here.array(key)), key

    # the same weights whether the store is read from the bucket or from the folder it came from
    cfg = _tiny("bidp", epochs=2)
    a = train(task_url, drawer, cfg, "quick", tmp_path / "from_bucket", resume=False)
    b = train(local, drawer, cfg, "quick", tmp_path / "from_folder", resume=False)
    assert a.store == pub.stores[AUGMENTED_STORE] and a.dataset_version == want
    assert a.fingerprint == b.fingerprint
    wa, wb = _weights(tmp_path / "from_bucket"), _weights(tmp_path / "from_folder")
    assert wa.keys() == wb.keys() and all(torch.equal(wa[k], wb[k]) for k in wa)


def test_an_interrupted_upload_leaves_the_previous_version(s3, drawer, tmp_path, monkeypatch):
    task_url = f"{s3}/interrupted"
    first = remote.publish(_dataset(tmp_path / "v1", drawer, rollouts=3), s3, "interrupted")
    second_dir = _dataset(tmp_path / "v2", drawer, rollouts=5)
    fs, _ = fsspec.core.url_to_fs(task_url)      # fsspec hands the publisher this same (cached) instance
    real_put = fs.put

    def put_then_fail(lpath, rpath, *args, **kwargs):
        if str(lpath).endswith(PLAIN_STORE):           # the augmented store is up, the plain one is not
            raise OSError("connection reset by peer")
        return real_put(lpath, rpath, *args, **kwargs)

    monkeypatch.setattr(fs, "put", put_then_fail)
    with pytest.raises(remote.RemoteDatasetError, match="publishing .*v2.* failed: connection reset"):
        remote.publish(second_dir, s3, "interrupted")
    assert remote.latest(task_url) == first              # readers still see the whole first version
    assert open_store(resolve_store(task_url, True)).info.dataset_version == first.dataset_version

    monkeypatch.setattr(fs, "put", real_put)
    second = remote.publish(second_dir, s3, "interrupted")  # the re-run completes
    assert second.dataset_version != first.dataset_version and remote.latest(task_url) == second
    assert open_store(resolve_store(task_url, False)).info.num_episodes == 5


def test_bad_locations_say_what_is_wrong(s3, tmp_path, monkeypatch):
    with pytest.raises(remote.RemoteDatasetError, match="YOTO_DATASETS_URL='/data/ds': expected an fsspec URL"):
        remote.datasets_url("/data/ds")
    monkeypatch.setenv(remote.DATASETS_URL_ENV, "s3://elsewhere/ds")
    assert remote.datasets_url() == "s3://elsewhere/ds" and remote.datasets_url("s3://b/x") == "s3://b/x"
    with pytest.raises(DatasetError, match=r"s3://yoto-test/datasets/never_published/LATEST.json: not found"):
        resolve_store(f"{s3}/never_published", True)
    with pytest.raises(remote.RemoteDatasetError, match="no augmented.zarr to publish"):
        remote.publish(tmp_path, s3, "empty")


def test_checkpoint_asset_trains_from_the_bucket_without_a_local_dataset(s3, tmp_path, monkeypatch):
    folder = _specs_folder(tmp_path)
    from assets_defs.factory import build_definitions
    from assets_defs.resources import RunsResource

    task = load_task(folder / "pick_box.yaml")
    local = write_dataset_dir(tmp_path / "made_elsewhere", ToyTask.from_spec(task.spec), rollouts=4, multiplier=1,
                              num_points=1024, dense_horizon=16)
    pub = remote.publish(local, s3, "pick_box")
    shutil.rmtree(local)
    runs = tmp_path / "runs"                               # this run's folder holds no augmented_dataset
    monkeypatch.setenv("YOTO_RUNS", str(runs))
    monkeypatch.setenv(remote.DATASETS_URL_ENV, s3)        # as a run pod's environment would set it
    defs = build_definitions(folder)
    assert RunsResource().datasets == s3
    key = dg.AssetKey(["pick_box", "checkpoint"])
    result = dg.materialize(list(defs.assets), resources=defs.resources, selection=[key], partition_key="bidp",
                            instance=dg.DagsterInstance.ephemeral())
    assert result.success
    meta = result.asset_materializations_for_node("pick_box__checkpoint")[0].metadata
    assert meta["dataset_store"].value == pub.stores[AUGMENTED_STORE]
    assert meta["dataset_version"].value == pub.dataset_version
    assert not (runs / "pick_box" / "augmented_dataset").exists()
