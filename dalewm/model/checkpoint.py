"""Self-contained, atomically written checkpoints and their loader.

A checkpoint holds everything needed to plan with the model and to trace where it came from: the
weights (backbone and heads), the model sizes, preset, variant and loss weights, the training settings
(lr, batch size, seed, ...), the action/state NormStats of the training split, the split itself, the
dataset's identity, task, resolution, raw action dimension, epoch and code version. It is a plain
dict of tensors and JSON-like values, read back with ``torch.load(weights_only=True)``.

Integrity: ``torch.load`` reads overwritten tensor bytes without complaint, so the loader first checks the
CRC-32 that the zip archive keeps for every member (any checkpoint, old ones included); a checkpoint
also records the SHA-256 of its whole content (``content_sha256``: every value and every tensor's bytes,
in sorted key order), which the loader recomputes, so an edit saved again with fresh CRCs is refused too.
Checkpoints written before the hash existed (no ``content_sha256``) still load, checked by the archive's
CRCs alone; the format name is unchanged so that code from before the hash still reads new checkpoints.
"""

from __future__ import annotations

import copy
import hashlib
import os
import uuid
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import torch

from dalewm.data.normalization import NormStats
from dalewm.errors import InputError
from dalewm.model.config import ModelConfig
from dalewm.model.objective import Objective
from dalewm.model.latent_world_model import LatentWorldModel
from dalewm.model.world_model import LeWorldModel
from dalewm.version import code_version

FORMAT = "dalewm-checkpoint/1"
HASH_KEY = "content_sha256"  # absent from checkpoints written before it existed
REQUIRED = ("format", "model_config", "preset", "variant", "weights", "train", "norm", "dataset", "task",
            "resolution", "raw_action_dim", "frameskip", "epoch", "global_step", "code_version", "state_dict")


def save_checkpoint(path: str | os.PathLike, model: LeWorldModel, *, preset: str, norm: NormStats,
                    dataset: dict, task: str, epoch: int, global_step: int, train: dict,
                    split: dict | None = None, sigreg_state: torch.Tensor | None = None,
                    losses: dict[str, float] | None = None) -> Path:
    """Write the checkpoint to ``path`` atomically (temp file in the same directory, fsync, rename)."""
    path = Path(path)
    payload = {
        "format": FORMAT,
        "model_config": model.cfg.to_dict(),
        "preset": preset,
        "variant": model.objective.variant,
        "weights": model.objective.weights,
        "train": dict(train),
        "norm": norm.to_dict(),
        "split": split,
        "dataset": dict(dataset),
        "task": task,
        "resolution": int(model.cfg.resolution),
        "raw_action_dim": int(model.raw_action_dim),
        "frameskip": int(model.frameskip),
        "epoch": int(epoch),
        "global_step": int(global_step),
        "losses": dict(losses or {}),
        "code_version": code_version(),
        "state_dict": {k: v.detach().to("cpu", copy=True).contiguous() for k, v in model.state_dict().items()},
        "sigreg_state": sigreg_state,
    }
    payload[HASH_KEY] = content_hash(payload)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.parent / f".{path.name}.tmp-{uuid.uuid4().hex[:8]}"
    try:
        with open(tmp, "wb") as f:
            torch.save(payload, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)
    return path


@dataclass
class Checkpoint:
    """A loaded checkpoint. ``world_model(device)`` gives the planner's LatentWorldModel (eval mode)."""

    path: Path
    task: str
    resolution: int
    preset: str
    objective: Objective
    epoch: int
    global_step: int
    norm: NormStats
    dataset: dict
    config: dict            # {"model": sizes, "train": lr, batch size, seed, ...}
    raw_action_dim: int
    frameskip: int
    code_version: str
    split: dict | None
    losses: dict
    sigreg_state: torch.Tensor | None = None
    _model: LeWorldModel | None = field(default=None, repr=False)

    @property
    def variant(self) -> str:
        return self.objective.variant

    @property
    def model_config(self) -> ModelConfig:
        return ModelConfig.from_dict(self.config["model"])

    @property
    def block_dim(self) -> int:
        return self.frameskip * self.raw_action_dim

    def model(self) -> LeWorldModel:
        """A fresh copy of the full module (backbone and heads) on the CPU, in train mode."""
        return copy.deepcopy(self._model).train()

    def world_model(self, device: torch.device | str = "cpu") -> LatentWorldModel:
        return LatentWorldModel(copy.deepcopy(self._model), device)


def initialise_from(model: LeWorldModel, ckpt: Checkpoint) -> list[str]:
    """Copy ``ckpt``'s backbone (must match exactly) and the heads both have into ``model``.

    Returns the names of the heads copied; the model's other heads keep their seeded initialisation.
    """
    sizes = {k: v for k, v in model.cfg.to_dict().items() if k not in ("lr", "batch_size")}
    theirs = {k: v for k, v in ckpt.config["model"].items() if k not in ("lr", "batch_size")}
    diff = sorted(k for k in sizes if sizes[k] != theirs.get(k))
    if diff:
        raise _fail(ckpt.path, "model_config", f"checkpoint model (preset {ckpt.preset}) does not match the configured "
                                               f"model: {diff[0]} is {theirs.get(diff[0])}, expected {sizes[diff[0]]}")
    if (ckpt.raw_action_dim, ckpt.frameskip) != (model.raw_action_dim, model.frameskip):
        raise _fail(ckpt.path, "raw_action_dim",
                    f"checkpoint acts in {ckpt.raw_action_dim}-D raw actions x {ckpt.frameskip}, "
                    f"the model in {model.raw_action_dim} x {model.frameskip}")
    source = ckpt._model
    model.load_state_dict({k: v for k, v in source.state_dict().items() if not k.startswith("heads.")} |
                          {k: v for k, v in model.state_dict().items() if k.startswith("heads.")})
    copied = [name for name in model.heads if name in source.heads]
    for name in copied:
        model.heads[name].load_state_dict(source.heads[name].state_dict())
    return copied


def content_hash(payload: dict) -> str:
    """SHA-256 of everything in ``payload`` but the hash itself: a changed value or tensor byte changes it."""
    h = hashlib.sha256()
    _digest(h, {k: v for k, v in payload.items() if k != HASH_KEY})
    return h.hexdigest()


def _digest(h, value) -> None:
    """Feed one value to ``h`` with its type and size, so that different structures never collide."""
    if isinstance(value, torch.Tensor):
        t = value.detach().to("cpu").contiguous()
        h.update(f"tensor {t.dtype} {tuple(t.shape)}\n".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy())
    elif isinstance(value, dict):
        h.update(f"dict {len(value)}\n".encode())
        for key in sorted(value, key=repr):
            h.update(f"{key!r}\n".encode())
            _digest(h, value[key])
    elif isinstance(value, (list, tuple)):
        h.update(f"{type(value).__name__} {len(value)}\n".encode())
        for item in value:
            _digest(h, item)
    else:  # str, int, float, bool, None: repr is exact for each
        h.update(f"{type(value).__name__} {value!r}\n".encode())


def _check_archive(path: Path) -> None:
    """Verify the CRC-32 of every member of the checkpoint's zip archive (torch.load does not)."""
    try:
        with zipfile.ZipFile(path) as archive:
            bad = archive.testzip()
    except Exception as exc:  # noqa: BLE001 - not a zip archive, truncated or unreadable: the same user error
        raise _fail(path, "checkpoint", f"not a readable checkpoint ({type(exc).__name__})") from exc
    if bad is not None:
        raise _fail(path, "checkpoint", f"content hash does not match: archive member {bad!r} fails its CRC-32 "
                                        "check (the file is corrupt)")


def _fail(path: Path, field_name: str, reason: str) -> InputError:
    return InputError(str(path), field_name, reason)


def load_checkpoint(path: str | os.PathLike, map_location: str | torch.device = "cpu") -> Checkpoint:
    """Read and verify a checkpoint: its bytes must match their hashes and its weights must load strictly
    into the model it describes. ``path`` may be an object-storage URL (fetched once into this node's cache)."""
    from dalewm.object_storage import fetch, is_remote

    if is_remote(path):
        try:
            path = fetch(path)
        except FileNotFoundError:
            raise _fail(Path(str(path)), "checkpoint", "no such object in object storage") from None
    path = Path(path)
    if not path.is_file():
        raise _fail(path, "checkpoint", "no such file" if not path.exists() else "not a file")
    _check_archive(path)
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - truncated, corrupt or foreign files are all the same user error
        raise _fail(path, "checkpoint", f"not a readable checkpoint ({type(exc).__name__})") from exc
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        found = payload.get("format") if isinstance(payload, dict) else type(payload).__name__
        raise _fail(path, "format", f"not a checkpoint of this project (format {found!r})")
    missing = [k for k in REQUIRED if k not in payload]
    if missing:
        raise _fail(path, missing[0], "missing from the checkpoint")
    try:
        cfg = ModelConfig.from_dict(payload["model_config"])
        objective = Objective(variant=payload["variant"], **payload["weights"])
        norm = NormStats.from_dict(payload["norm"])
    except (TypeError, ValueError, KeyError) as exc:
        raise _fail(path, "model_config", f"invalid configuration ({exc})") from exc
    with torch.device("meta"):
        model = LeWorldModel(cfg, int(payload["raw_action_dim"]), objective, seed=int(payload["train"].get("seed", 0)),
                             frameskip=int(payload["frameskip"]))
    state = payload["state_dict"]
    try:
        result = model.load_state_dict(state, strict=False, assign=True)
    except RuntimeError as exc:
        raise _fail(path, "state_dict", f"weights do not match the configured model ({_first_line(exc)})") from exc
    if result.missing_keys or result.unexpected_keys:
        parts = [f"{label} {', '.join(keys[:3])}{' ...' if len(keys) > 3 else ''}"
                 for label, keys in (("missing", result.missing_keys), ("unexpected", result.unexpected_keys)) if keys]
        raise _fail(path, "state_dict", f"weights do not match the configured model ({'; '.join(parts)})")
    # checked after the structure, whose errors say more about a file edited on purpose
    if HASH_KEY in payload and content_hash(payload) != payload[HASH_KEY]:
        raise _fail(path, HASH_KEY, "content hash does not match: the weights or settings differ from those "
                                    "saved (the file was changed after it was written)")
    model = model.to(map_location)
    return Checkpoint(
        path=path, task=str(payload["task"]), resolution=int(payload["resolution"]), preset=str(payload["preset"]),
        objective=objective, epoch=int(payload["epoch"]),
        global_step=int(payload["global_step"]), norm=norm, dataset=dict(payload["dataset"]),
        config={"model": cfg.to_dict(), "train": dict(payload["train"])},
        raw_action_dim=int(payload["raw_action_dim"]), frameskip=int(payload["frameskip"]),
        code_version=str(payload["code_version"]), split=payload.get("split"), losses=dict(payload.get("losses") or {}),
        sigreg_state=payload.get("sigreg_state"), _model=model,
    )


def _first_line(exc: Exception) -> str:
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    detail = [ln for ln in lines if "size mismatch" in ln or "Missing" in ln or "Unexpected" in ln]
    return (detail or lines or [type(exc).__name__])[0][:200]
