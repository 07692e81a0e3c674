"""The on-disk dataset (one Zarr group), its writer, its reader and the trajectory-level split.

Layout (SPEC section 4): per-step arrays ``pixels`` (uint8, N x R x R x 3), ``action`` (float32, N x A:
the raw action applied at that row; NaN on each episode's last row, which has none), ``state``
(float64, N x state_dim: the full simulator state), ``task_state`` (float64, N x Dt: the diagnostic
state), ``episode_index`` and ``step_index`` (int32, N); per-episode ``episode_offset`` and
``episode_length`` (int64, E) and ``episode_success`` (int8, E: 1/0 whether the collecting policy
reached its own goal, -1 when it has none). Attributes: task, policy, seed, resolution, num_episodes,
num_steps, code_version, fingerprint, chunk_checksums, complete. Every array carries ``dimension_names``.

A dataset is written into a hidden sibling directory and renamed into place only when complete, so
an interrupted collection never leaves a directory that looks like a dataset.

Integrity: zarr reads a missing chunk as the fill value (zeros) and decodes whatever bytes a chunk file
holds, so every chunk is written (even an all-zero one) with a CRC-32C that zarr checks on each read
(attribute ``chunk_checksums``), and opening a dataset checks that every chunk exists. Datasets written
before (no ``chunk_checksums``; zarr skipped all-zero chunks) still open: their missing chunks are
refused in the arrays that never hold an all-zero chunk, and reading all their pixels recomputes the
fingerprint, which covers their frames, actions and states. The format name is unchanged so that code
from before the checksums still reads new datasets.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import zarr
from zarr.codecs import Crc32cCodec, ZstdCodec
from zarr.core.sync import sync

from dalewm.errors import InputError

FORMAT = "dalewm-dataset/1"
# zarr's default compression plus a checksum of every chunk, and every chunk stored even when all zero,
# so that a missing chunk file is always a defect (zarr would read it as zeros)
ARRAY_OPTIONS = {"compressors": (ZstdCodec(), Crc32cCodec()), "config": {"write_empty_chunks": True}}
CHUNK_CHECKSUMS = "crc32c"  # the ``chunk_checksums`` attribute of datasets written with ARRAY_OPTIONS
# arrays whose chunks a dataset without chunk checksums may lack: all-zero episode indices, offsets, successes
LEGACY_SPARSE = ("episode_index", "episode_offset", "episode_success")

STEP_ARRAYS: dict[str, tuple[str, ...]] = {
    "pixels": ("step", "height", "width", "channel"),
    "action": ("step", "action_dim"),
    "state": ("step", "state_dim"),
    "task_state": ("step", "task_state_dim"),
    "episode_index": ("step",),
    "step_index": ("step",),
}
EPISODE_ARRAYS: dict[str, tuple[str, ...]] = {
    "episode_offset": ("episode",),
    "episode_length": ("episode",),
    "episode_success": ("episode",),
}
REQUIRED_ATTRS = ("format", "task", "policy", "seed", "resolution", "num_episodes", "num_steps",
                  "code_version", "fingerprint", "complete")


@dataclass
class EpisodeRecord:
    """One collected episode: L observation rows and the L - 1 actions between them."""

    pixels: np.ndarray      # (L, R, R, 3) uint8
    action: np.ndarray      # (L, A): row L-1 is NaN
    state: np.ndarray       # (L, state_dim)
    task_state: np.ndarray  # (L, Dt)
    success: int = -1       # 1/0: the policy reached its own goal; -1: not applicable

    def __len__(self) -> int:
        return self.pixels.shape[0]


def _chunk_rows(row_bytes: int, target: int = 4 << 20) -> int:
    return int(max(1, min(4096, target // max(1, row_bytes))))


def _hash_episode(h, action: np.ndarray, state: np.ndarray, task_state: np.ndarray, pixels: np.ndarray) -> None:
    """Add one episode to the fingerprint (the writer and the reader's check share this order)."""
    for values in (action.astype(np.float32, copy=False), state, task_state):
        h.update(np.ascontiguousarray(values).tobytes())
    h.update(hashlib.sha256(np.ascontiguousarray(pixels)).digest())


def _fingerprint(h) -> str:
    return h.hexdigest()[:16]


class DatasetWriter:
    """Appends episodes in order into a staging group; ``commit`` renames it to ``out`` atomically."""

    def __init__(self, out: str | os.PathLike, *, overwrite: bool = False):
        self.out = Path(out)
        if self.out.exists() and not self.out.is_dir():
            raise InputError(str(self.out), "--out", "exists and is not a directory")
        if self.out.is_dir() and any(self.out.iterdir()) and not overwrite:
            raise InputError(str(self.out), "--out", "exists and is not empty (pass --overwrite to replace it)")
        self.out.parent.mkdir(parents=True, exist_ok=True)
        if not os.access(self.out.parent, os.W_OK):
            raise InputError(str(self.out.parent), "--out", "directory is not writable")
        self.staging = self.out.parent / f".{self.out.name}.partial-{uuid.uuid4().hex[:8]}"
        self._group = zarr.open_group(str(self.staging), mode="w")
        self._arrays: dict[str, zarr.Array] = {}
        self._rows = 0
        self._offsets: list[int] = []
        self._lengths: list[int] = []
        self._success: list[int] = []
        self._hash = hashlib.sha256()

    def _ensure_arrays(self, ep: EpisodeRecord) -> None:
        if self._arrays:
            return
        specs = {
            "pixels": (ep.pixels.shape[1:], np.uint8),
            "action": (ep.action.shape[1:], np.float32),
            "state": (ep.state.shape[1:], np.float64),
            "task_state": (ep.task_state.shape[1:], np.float64),
            "episode_index": ((), np.int32),
            "step_index": ((), np.int32),
        }
        for name, (tail, dtype) in specs.items():
            row_bytes = int(np.prod(tail, dtype=np.int64)) * np.dtype(dtype).itemsize
            self._arrays[name] = self._group.create_array(
                name, shape=(0, *tail), dtype=dtype, chunks=(_chunk_rows(row_bytes), *tail),
                dimension_names=STEP_ARRAYS[name], fill_value=0, **ARRAY_OPTIONS,
            )

    def append(self, ep: EpisodeRecord) -> None:
        n = len(ep)
        if n < 2:
            raise ValueError("an episode needs at least two rows")
        for name in ("action", "state", "task_state"):
            if getattr(ep, name).shape[0] != n:
                raise ValueError(f"episode arrays disagree on length: {name}")
        self._ensure_arrays(ep)
        e = len(self._lengths)
        rows = {
            "pixels": ep.pixels.astype(np.uint8, copy=False),
            "action": ep.action.astype(np.float32),
            "state": ep.state.astype(np.float64),
            "task_state": ep.task_state.astype(np.float64),
            "episode_index": np.full(n, e, dtype=np.int32),
            "step_index": np.arange(n, dtype=np.int32),
        }
        start = self._rows
        for name, values in rows.items():
            arr = self._arrays[name]
            arr.resize((start + n, *arr.shape[1:]))
            arr[start:start + n] = values
        _hash_episode(self._hash, rows["action"], rows["state"], rows["task_state"], rows["pixels"])
        self._offsets.append(start)
        self._lengths.append(n)
        self._success.append(int(ep.success))
        self._rows += n

    def commit(self, attrs: dict) -> Path:
        """Write the per-episode arrays and attributes, mark complete, and move into place."""
        if not self._lengths:
            raise ValueError("no episodes to write")
        for name, values, dtype in (("episode_offset", self._offsets, np.int64),
                                    ("episode_length", self._lengths, np.int64),
                                    ("episode_success", self._success, np.int8)):
            self._group.create_array(name, data=np.asarray(values, dtype=dtype),
                                     dimension_names=EPISODE_ARRAYS[name], **ARRAY_OPTIONS)
        meta = dict(attrs)
        meta.update(format=FORMAT, num_episodes=len(self._lengths), num_steps=self._rows,
                    fingerprint=_fingerprint(self._hash), chunk_checksums=CHUNK_CHECKSUMS, complete=True)
        self._group.attrs.update(meta)
        if self.out.exists():
            trash = self.out.parent / f".{self.out.name}.old-{uuid.uuid4().hex[:8]}"
            os.rename(self.out, trash)
            os.rename(self.staging, self.out)
            shutil.rmtree(trash, ignore_errors=True)
        else:
            os.rename(self.staging, self.out)
        return self.out

    def abort(self) -> None:
        shutil.rmtree(self.staging, ignore_errors=True)


def _stored_keys(group: zarr.Group) -> set[str]:
    """Every key in the group's store, from one listing (``Array.nchunks_initialized`` lists the store
    once per array and compares every expected key with every stored one)."""
    async def listing() -> set[str]:
        return {key async for key in group.store.list_prefix(group.path)}

    return sync(listing())


def _missing_chunk(array: zarr.Array, stored: set[str]) -> tuple[int, ...] | None:
    """Grid position of the first chunk of ``array`` whose key is not among ``stored``."""
    for position in np.ndindex(*array.cdata_shape):
        if f"{array.path}/{array.metadata.encode_chunk_key(position)}" not in stored:
            return tuple(int(i) for i in position)
    return None


class Dataset:
    """A complete dataset opened for reading; small arrays in memory, pixels on first use.

    Opening checks that every chunk exists and zarr checks each chunk's checksum as it is read; in a
    dataset without chunk checksums, reading all pixels rechecks the fingerprint instead (SHA-256 of
    every frame: slower than the read itself on a slow CPU, so only where nothing else guards them).
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        where = str(self.path)
        if not self.path.is_dir():
            raise InputError(where, "dataset", "no such dataset directory")
        try:
            group = zarr.open_group(str(self.path), mode="r")
        except Exception as exc:  # noqa: BLE001 - any unreadable store is the same user error
            raise InputError(where, "dataset", f"not a readable Zarr group ({type(exc).__name__})") from exc
        attrs = dict(group.attrs)
        if attrs.get("format") != FORMAT:
            raise InputError(where, "format", f"not a dataset of this project (format {attrs.get('format')!r})")
        if not attrs.get("complete"):
            raise InputError(where, "complete", "dataset is incomplete (an interrupted collection?)")
        missing = [k for k in REQUIRED_ATTRS if k not in attrs]
        if missing:
            raise InputError(where, "attrs", f"missing attribute(s) {', '.join(missing)}")
        names = set(group.array_keys())
        for name in (*STEP_ARRAYS, *EPISODE_ARRAYS):
            if name not in names:
                raise InputError(where, name, "dataset is missing this array")
        self._checksummed = attrs.get("chunk_checksums") == CHUNK_CHECKSUMS
        stored = _stored_keys(group)
        for name in (*STEP_ARRAYS, *EPISODE_ARRAYS):
            if not self._checksummed and name in LEGACY_SPARSE:
                continue
            array = group[name]
            position = _missing_chunk(array, stored)
            if position is not None:  # arrays are chunked along rows only: name the rows lost
                first = position[0] * array.chunks[0]
                last = min(first + array.chunks[0], array.shape[0]) - 1
                raise InputError(where, name, f"the chunk of rows {first} to {last} ({position[0] + 1} of "
                                              f"{array.nchunks}) is missing from the store (zarr would read it "
                                              "as zeros)")
        self.attrs = attrs
        self._group = group
        self.action = np.asarray(self._read("action", slice(None)), dtype=np.float64)
        self.state = np.asarray(self._read("state", slice(None)), dtype=np.float64)
        self.task_state = np.asarray(self._read("task_state", slice(None)), dtype=np.float64)
        self.episode_offset = np.asarray(self._read("episode_offset", slice(None)), dtype=np.int64)
        self.episode_length = np.asarray(self._read("episode_length", slice(None)), dtype=np.int64)
        self.episode_success = np.asarray(self._read("episode_success", slice(None)), dtype=np.int8)
        n = int(attrs["num_steps"])
        for name, arr in (("action", self.action), ("state", self.state), ("task_state", self.task_state)):
            if arr.shape[0] != n:
                raise InputError(where, name, f"has {arr.shape[0]} rows, attrs say {n}")
        if group["pixels"].shape[0] != n:
            raise InputError(where, "pixels", f"has {group['pixels'].shape[0]} rows, attrs say {n}")
        if self.episode_length.sum() != n or len(self.episode_length) != int(attrs["num_episodes"]):
            raise InputError(where, "episode_length", "does not add up to the dataset's rows")
        if not np.array_equal(self.episode_offset, np.cumsum(self.episode_length) - self.episode_length):
            raise InputError(where, "episode_offset", "does not match the episode lengths")
        self._pixels: np.ndarray | None = None

    def _read(self, name: str, selection, orthogonal: bool = False) -> np.ndarray:
        """Read ``selection`` of array ``name``; a chunk that fails to decode is an InputError."""
        array = self._group[name]
        try:
            return array.get_orthogonal_selection(selection) if orthogonal else array[selection]
        except (ValueError, RuntimeError, OSError) as exc:  # checksum, decompression or size errors
            detail = str(exc).split("\n")[0].split(". ")[0][:100]  # zarr's checksum message goes on with bytes
            raise InputError(str(self.path), name, f"a chunk is corrupt or unreadable ({type(exc).__name__}"
                                                   f"{': ' + detail if detail else ''})") from exc

    def _check_fingerprint(self, pixels: np.ndarray) -> None:
        """Recompute the fingerprint from the data in memory; a mismatch means the data changed on disk."""
        h = hashlib.sha256()
        for start, length in zip(self.episode_offset.tolist(), self.episode_length.tolist()):
            rows = slice(start, start + length)
            _hash_episode(h, self.action[rows], self.state[rows], self.task_state[rows], pixels[rows])
        if _fingerprint(h) != str(self.attrs["fingerprint"]):
            raise InputError(str(self.path), "fingerprint", f"the data does not match the recorded fingerprint "
                                                            f"{self.attrs['fingerprint']} (it is {_fingerprint(h)}): "
                                                            "the dataset was changed after it was written")

    # -- identity ---------------------------------------------------------------------------------
    @property
    def task(self) -> str:
        return str(self.attrs["task"])

    @property
    def resolution(self) -> int:
        return int(self.attrs["resolution"])

    @property
    def num_episodes(self) -> int:
        return int(self.attrs["num_episodes"])

    @property
    def raw_action_dim(self) -> int:
        return int(self.action.shape[1])

    def identity(self) -> dict:
        """What a checkpoint records about the data it was trained on."""
        keys = ("task", "policy", "seed", "resolution", "num_episodes", "num_steps", "fingerprint", "code_version")
        return {k: self.attrs[k] for k in keys} | {"path": str(self.path.resolve())}

    # -- rows ---------------------------------------------------------------------------------------
    @property
    def pixels(self) -> np.ndarray:
        """All frames, read once (checked chunk by chunk, or against the fingerprint) and kept in memory."""
        if self._pixels is None:
            pixels = np.asarray(self._read("pixels", slice(None)))
            if not self._checksummed:
                self._check_fingerprint(pixels)
            self._pixels = pixels
        return self._pixels

    def frames(self, rows: np.ndarray) -> np.ndarray:
        """Frames at global rows without loading the whole array when it is not in memory yet."""
        rows = np.asarray(rows, dtype=np.int64)
        if self._pixels is not None:
            return self._pixels[rows]
        order = np.argsort(rows)
        out = np.empty((len(rows), *self._group["pixels"].shape[1:]), dtype=np.uint8)
        out[order] = self._read("pixels", (rows[order],), orthogonal=True)
        return out

    def row(self, episode: int, step: int) -> int:
        if not 0 <= step < self.episode_length[episode]:
            raise IndexError(f"step {step} outside episode {episode} of length {self.episode_length[episode]}")
        return int(self.episode_offset[episode] + step)

    def action_rows(self, episodes: np.ndarray) -> np.ndarray:
        """Global rows of ``episodes`` that carry an action (every row but each episode's last)."""
        return np.concatenate([np.arange(self.episode_offset[e], self.episode_offset[e] + self.episode_length[e] - 1)
                               for e in np.asarray(episodes)])

    def norm_stats(self, train_episodes: np.ndarray):
        from dalewm.data.normalization import NormStats

        rows = self.action_rows(train_episodes)
        return NormStats.fit(self.action[rows], self.task_state[rows])


def open_dataset(path: str | os.PathLike) -> Dataset:
    """The dataset at a local path or an object-storage URL (fetched once into this node's cache)."""
    from dalewm.object_storage import fetch, is_remote

    if is_remote(path):
        try:
            path = fetch(path)
        except FileNotFoundError:
            raise InputError(str(path), "dataset", "no such dataset in object storage") from None
    return Dataset(path)


@dataclass(frozen=True)
class Split:
    """Trajectory-level split: no validation episode ever contributes a training clip."""

    train: np.ndarray  # sorted episode indices
    val: np.ndarray
    seed: int
    val_fraction: float

    def to_dict(self) -> dict:
        return {"train": self.train.tolist(), "val": self.val.tolist(), "seed": self.seed,
                "val_fraction": self.val_fraction}


def split_episodes(num_episodes: int, seed: int = 0, val_fraction: float = 0.1) -> Split:
    """A fixed 0.9/0.1 (by default) split of episode indices drawn from ``seed``."""
    if num_episodes < 2:
        raise ValueError(f"a split needs at least 2 episodes, got {num_episodes}")
    if not 0.0 < val_fraction < 1.0:
        raise ValueError(f"val_fraction must be in (0, 1), got {val_fraction}")
    perm = np.random.default_rng(np.random.SeedSequence([seed, 0x5B11])).permutation(num_episodes)
    n_val = min(num_episodes - 1, max(1, int(round(val_fraction * num_episodes))))
    return Split(np.sort(perm[n_val:]), np.sort(perm[:n_val]), int(seed), float(val_fraction))


def dataset_summary(ds: Dataset) -> str:
    succ = ds.episode_success[ds.episode_success >= 0]
    rate = f", policy success {succ.mean():.0%} of {len(succ)}" if len(succ) else ""
    return (f"{ds.task} dataset: {ds.num_episodes} episodes, {int(ds.attrs['num_steps'])} steps, "
            f"{ds.resolution}px, policy {ds.attrs['policy']}{rate}")


def read_attrs(path: str | os.PathLike) -> dict:
    """Attributes of a dataset without opening its arrays (for listing)."""
    meta = Path(path) / "zarr.json"
    return json.loads(meta.read_text()).get("attributes", {}) if meta.exists() else {}
