"""Training stores on object storage: publish an augmented_dataset folder's stores under an fsspec URL
(``s3://bucket/prefix``, ``gs://...``, ``memory://...``) and find them there again.

Layout under the datasets URL:

    <url>/<task>/<dataset_version>/augmented.zarr     the stores, as written locally (zarr format 2)
    <url>/<task>/<dataset_version>/plain.zarr
    <url>/<task>/LATEST.json                          {"dataset_version": ..., "stores": {...}}

Object stores have no rename, so publishing is content-addressed: the version folder is uploaded
whole first, LATEST.json (one PUT, atomic on every object store) last. A reader therefore sees the
previous dataset or the new one, never half of one; an interrupted upload leaves LATEST.json on the
previous version and the next publish of the same version starts that folder again.

Credentials and endpoints come from fsspec's own configuration (for S3: the AWS_* variables, or
FSSPEC_S3_ENDPOINT_URL for MinIO, Ceph or a local test server), so nothing here is S3-specific.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import fsspec
import zarr

from . import layout as L

LATEST = "LATEST.json"
DATASETS_URL_ENV = "YOTO_DATASETS_URL"


class RemoteDatasetError(RuntimeError):
    """Publishing to or reading from the datasets URL failed; the message names the URL."""


def is_url(location: str | os.PathLike) -> bool:
    """True for an fsspec URL other than a plain local path (file:// counts as local)."""
    text = str(location)
    return "://" in text and not text.startswith("file://")


def datasets_url(explicit: str | None = None) -> str:
    """The datasets URL: the argument, else $YOTO_DATASETS_URL, else "" (datasets stay in the run folder)."""
    url = (explicit or os.environ.get(DATASETS_URL_ENV, "")).strip()
    if url and not is_url(url):
        raise RemoteDatasetError(f"{DATASETS_URL_ENV}={url!r}: expected an fsspec URL such as s3://bucket/prefix; "
                                 f"a local folder is the run folder itself ($YOTO_RUNS)")
    return url


def join(url: str, *parts: str) -> str:
    return "/".join([url.rstrip("/"), *(p.strip("/") for p in parts)])


def task_url(url: str, task: str) -> str:
    """Where a task's published datasets live under the datasets URL (LATEST.json and the versions)."""
    return join(url, task)


@dataclass(frozen=True)
class RemoteDataset:
    """Where one published dataset version lives."""
    task_url: str
    dataset_version: str
    stores: dict[str, str]          # store name (augmented.zarr, plain.zarr) -> its URL


def _fs(url: str):
    try:
        fs, _ = fsspec.core.url_to_fs(url)
    except (ImportError, ValueError) as exc:
        raise RemoteDatasetError(f"{url}: no fsspec filesystem for this URL ({exc}); install the package "
                                 f"that provides it (s3fs for s3://, gcsfs for gs://)") from exc
    return fs


def _version(store: Path) -> str:
    attrs = json.loads((store / ".zattrs").read_text())
    return str(attrs["dataset_version"])


def publish(dataset_dir: str | os.PathLike, url: str, task: str) -> RemoteDataset:
    """Upload the stores of a local augmented_dataset folder to <url>/<task>/<version>/ and point
    <url>/<task>/LATEST.json at them. Returns where they are."""
    local = Path(dataset_dir)
    names = [n for n in (L.AUGMENTED_STORE, L.PLAIN_STORE) if (local / n / ".zgroup").is_file()]
    if L.AUGMENTED_STORE not in names:
        raise RemoteDatasetError(f"{local}: no {L.AUGMENTED_STORE} to publish to {url}")
    version = _version(local / L.AUGMENTED_STORE)
    folder = task_url(url, task)
    version_url = join(folder, version)
    fs = _fs(folder)
    try:
        fs.makedirs(folder, exist_ok=True)   # on S3 this creates the bucket if it is missing
        if fs.exists(version_url):    # an earlier, possibly interrupted, upload of this version
            fs.rm(version_url, recursive=True)
        stores = {}
        for name in names:
            target = join(version_url, name)
            fs.put(str(local / name), target, recursive=True)
            stores[name] = target
        pointer = {"dataset_version": version, "stores": {n: join(version, n) for n in names}}
        fs.pipe_file(join(folder, LATEST), json.dumps(pointer, indent=1, sort_keys=True).encode())
    except OSError as exc:
        raise RemoteDatasetError(f"publishing {local} to {version_url} failed: {exc}") from exc
    return RemoteDataset(task_url=folder, dataset_version=version, stores=stores)


def latest(folder: str) -> RemoteDataset:
    """The dataset version <folder>/LATEST.json points at (folder: task_url(...))."""
    fs = _fs(folder)
    pointer_url = join(folder, LATEST)
    try:
        pointer = json.loads(fs.cat_file(pointer_url))
    except FileNotFoundError:
        raise RemoteDatasetError(f"{pointer_url}: not found; materialize augmented_dataset with the "
                                 f"datasets URL set first") from None
    except (OSError, ValueError) as exc:
        raise RemoteDatasetError(f"{pointer_url}: unreadable ({exc})") from exc
    try:
        stores = {n: join(folder, rel) for n, rel in pointer["stores"].items()}
        return RemoteDataset(task_url=folder, dataset_version=str(pointer["dataset_version"]), stores=stores)
    except (KeyError, AttributeError, TypeError) as exc:
        raise RemoteDatasetError(f"{pointer_url}: expected dataset_version and stores, got {pointer!r}") from exc


def has_group(url: str) -> bool:
    """A zarr format-2 group at this URL."""
    return _fs(url).exists(join(url, ".zgroup"))


def open_group(url: str) -> zarr.Group:
    """A read-only zarr group over the store at this URL."""
    store = zarr.storage.FsspecStore.from_url(url, read_only=True)
    return zarr.open_group(store, mode="r", zarr_format=L.ZARR_FORMAT)
