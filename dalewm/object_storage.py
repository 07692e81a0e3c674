"""Stores, datasets and checkpoints in object storage (``s3://bucket/prefix``, through fsspec and s3fs).

Everything written under a result store is written once, whole, and then only read (a dataset, a training
run's checkpoints, a job record; a record replaced by a rerun is written again whole). So object storage is
used through node-local copies, not file by file: ``fetch(url)`` downloads a finished file or tree once into
this node's cache and returns where it lies; ``publish(local, url, last=...)`` uploads a finished local tree
with its commit marker (``zarr.json``, a training run's ``train_result.json``) last, so whoever sees the
marker sees every file it commits. The cache mirrors the URL (``s3://bucket/a/b`` is ``CACHE/s3/bucket/a/b``)
and is also where the orchestrator keeps a remote store's working copy, so what a node wrote itself is
already there. ``CACHE`` is ``$DALEWM_CACHE``, else ``~/.cache/dalewm``.

Credentials and the endpoint come from the environment, as for every AWS client: ``AWS_ACCESS_KEY_ID``,
``AWS_SECRET_ACCESS_KEY``, ``AWS_DEFAULT_REGION`` and, for an S3-compatible server (MinIO, Ceph, moto),
``AWS_ENDPOINT_URL``.
"""

from __future__ import annotations

import os
import shutil
import uuid
from collections.abc import Sequence
from pathlib import Path

PROTOCOLS = ("s3",)   # what a store URL may name: the lock needs S3's conditional writes


def is_storage_error(exc: BaseException) -> bool:
    """Whether ``exc`` is object storage failing (unreachable, refused, throttled) rather than a bug: s3fs
    maps most failures to OSError, the connection errors of botocore and aiohttp arrive as they are."""
    return isinstance(exc, OSError) or type(exc).__module__.split(".")[0] in ("botocore", "aiobotocore", "aiohttp")


def is_remote(path: str | os.PathLike) -> bool:
    """Whether ``path`` is an object-storage URL (``s3://...``) rather than a local path."""
    return "://" in str(path) and not str(path).startswith("file://")


def protocol(url: str) -> str:
    return str(url).split("://", 1)[0]


def cache_root() -> Path:
    """This node's cache of remote files (and the working copies of remote stores)."""
    return Path(os.environ.get("DALEWM_CACHE") or Path.home() / ".cache" / "dalewm").absolute()


def normalize(url: str) -> str:
    """``url`` without a trailing slash; refuses ``.`` and ``..`` segments (they would leave the cache)."""
    proto, rest = str(url).split("://", 1)
    parts = [p for p in rest.split("/") if p]
    if not parts or any(p in (".", "..") for p in parts):
        raise ValueError(f"{url}: not an object-storage location (bucket/key without '.' or '..' parts)")
    return f"{proto}://{'/'.join(parts)}"


def join(url: str, *parts: str) -> str:
    return "/".join([normalize(url), *(p.strip("/") for p in parts if p)])


def local_path(url: str) -> Path:
    """Where ``url`` lies in this node's cache."""
    proto, rest = normalize(url).split("://", 1)
    return cache_root() / proto / Path(*rest.split("/"))


def filesystem(url: str):
    """(fsspec filesystem, the path it knows ``url`` by)."""
    import fsspec

    return fsspec.core.url_to_fs(normalize(url))


def exists(path: str | os.PathLike) -> bool:
    """Whether a local path or a remote object / prefix exists."""
    if not is_remote(path):
        return Path(path).exists()
    fs, key = filesystem(str(path))
    return fs.exists(key)


def read_bytes(url: str) -> bytes | None:
    """A remote object's bytes, or None when it is not there."""
    fs, key = filesystem(url)
    try:
        return fs.cat_file(key)
    except FileNotFoundError:
        return None


def fetch(path: str | os.PathLike) -> Path:
    """A local path as it is; a remote file or tree downloaded once into the cache (whole: it is assembled
    beside its place and renamed there) and its local path. A missing remote raises FileNotFoundError."""
    if not is_remote(path):
        return Path(path)
    from filelock import FileLock

    url = normalize(str(path))
    local = local_path(url)
    if local.exists():
        return local
    local.parent.mkdir(parents=True, exist_ok=True)
    with FileLock(str(local.parent / f".{local.name}.fetch-lock")):
        if local.exists():
            return local
        fs, key = filesystem(url)
        info = fs.info(key)   # FileNotFoundError when absent
        tmp = local.parent / f".{local.name}.fetch-{uuid.uuid4().hex[:8]}"
        try:
            if info["type"] == "directory":
                keys = [k for k in fs.find(key) if k != key]
                dest = [str(tmp / Path(*k[len(key):].strip("/").split("/"))) for k in keys]
                for d in dest:
                    Path(d).parent.mkdir(parents=True, exist_ok=True)
                if keys:
                    fs.get(keys, dest)
                else:
                    tmp.mkdir()
            else:
                fs.get_file(key, str(tmp))
            os.rename(tmp, local)
        finally:
            if tmp.is_dir():
                shutil.rmtree(tmp, ignore_errors=True)
            elif tmp.exists():
                tmp.unlink()
    return local


def publish(local: str | os.PathLike, url: str, *, last: Sequence[str] = ()) -> None:
    """Upload the file or tree at ``local`` to ``url``; the tree's files named in ``last`` (paths relative to
    ``local``) go after all others, in that order: they are what commits the rest."""
    local = Path(local)
    fs, key = filesystem(url)
    if local.is_file():
        fs.put_file(str(local), key)
        return
    files = sorted(p.relative_to(local).as_posix() for p in local.rglob("*")
                   if p.is_file() and ".fetch-" not in p.name)
    first = [f for f in files if f not in last]
    if first:
        fs.put([str(local / f) for f in first], [f"{key}/{f}" for f in first])
    for f in last:
        if f in files:
            fs.put_file(str(local / f), f"{key}/{f}")


def remove(url: str, *, first: Sequence[str] = ()) -> None:
    """Delete the remote tree at ``url`` (nothing when absent); ``first`` (relative keys, its commit markers)
    go before the rest, so no reader sees a marker without its files."""
    fs, key = filesystem(url)
    for f in first:
        try:
            fs.rm_file(f"{key}/{f}")
        except FileNotFoundError:
            pass
    if fs.exists(key):
        fs.rm(key, recursive=True)
    fs.invalidate_cache(key)


def listing(url: str) -> dict[str, str]:
    """Every object under ``url``: relative key -> ETag (what changes when an object is rewritten)."""
    fs, key = filesystem(url)
    fs.invalidate_cache(key)
    try:
        found = fs.find(key, detail=True)
    except FileNotFoundError:
        return {}
    return {k[len(key):].strip("/"): str(info.get("ETag") or info.get("size"))
            for k, info in found.items() if info.get("type") != "directory" and k != key}


def download(url: str, keys: Sequence[str], local: str | os.PathLike) -> None:
    """Download the objects ``keys`` (relative to ``url``) to the same paths under ``local``, each
    replacing its file in one step."""
    if not keys:
        return
    fs, key = filesystem(url)
    local = Path(local)
    tag = uuid.uuid4().hex[:8]
    tmp = [local / f"{k}.fetch-{tag}" for k in keys]
    for t in tmp:
        t.parent.mkdir(parents=True, exist_ok=True)
    fs.get([f"{key}/{k}" for k in keys], [str(t) for t in tmp])
    for k, t in zip(keys, tmp):
        os.replace(t, local / k)
