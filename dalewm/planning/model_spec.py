"""Model specifications: the plain dicts that name a world model to plan with, and their loader.

``{'kind': 'checkpoint', 'path': str}``: a trained LeWM / DA-LeWM checkpoint
(``dalewm.model.checkpoint.load_checkpoint(path).world_model(device)``).
``{'kind': 'oracle', 'task': str, 'dataset': str, 'split_seed': int = 0, 'cost': str | None = None}``:
the simulator as a world model, with the action statistics of the dataset's training split, planning
on the real cost ``cost`` (None: the task's ``ORACLE_COST``; ``OracleWorldModel``); with ``'sigma':
float`` (and ``'noise_seed': int = 0``) the noisy oracle, whose predictions carry N(0, sigma^2) error
(``dalewm.planning.noisy_oracle``).
``{'kind': 'instance', 'model': WorldModel, 'task': str, 'norm': NormStats}``: an already built
model object (tests and benchmarks; it is pickled to wherever it is loaded and keeps its device).

A spec is data, so a restarted model server rebuilds the same models from the same specs.
"""

from __future__ import annotations

from dataclasses import dataclass

from dalewm.data.normalization import NormStats
from dalewm.errors import InputError
from dalewm.planning.protocol import WorldModel

KINDS = ("checkpoint", "oracle", "instance")


@dataclass(frozen=True)
class ModelInfo:
    """What the rest of the evaluation needs to know about a model besides its protocol."""

    kind: str
    name: str                 # the variant of a checkpoint, "oracle", or the instance's class name
    task: str
    resolution: int | None    # frame size it encodes (None: any; the oracle ignores pixels)
    norm: NormStats           # action statistics: decode plans into raw actions with these
    latent_dim: int
    block_dim: int
    split: dict | None = None           # the training split a checkpoint recorded
    dataset_fingerprint: str | None = None


def check_spec(spec, where: str = "model") -> dict:
    """The spec as a dict, or an InputError naming what is wrong with it."""
    if not isinstance(spec, dict) or spec.get("kind") not in KINDS:
        kind = spec.get("kind") if isinstance(spec, dict) else type(spec).__name__
        raise InputError(where, "kind", f"unknown model kind {kind!r}; known: {', '.join(KINDS)}")
    need = {"checkpoint": ("path",), "oracle": ("task", "dataset"), "instance": ("model", "task", "norm")}[spec["kind"]]
    for key in need:
        if key not in spec:
            raise InputError(where, key, f"a {spec['kind']} model spec needs {key!r}")
    return spec


def _checkpoint_info(ckpt) -> ModelInfo:
    return ModelInfo(kind="checkpoint", name=ckpt.variant, task=ckpt.task, resolution=ckpt.resolution, norm=ckpt.norm,
                     latent_dim=ckpt.model_config.latent_dim, block_dim=ckpt.block_dim, split=ckpt.split,
                     dataset_fingerprint=(ckpt.dataset or {}).get("fingerprint"))


def _oracle_info(spec: dict, where: str):
    from dalewm.data.dataset import open_dataset, split_episodes
    from dalewm.envs import TASK_NAMES
    from dalewm.planning.actions import FRAMESKIP
    from dalewm.planning.oracle import oracle_latent_dim

    if spec["task"] not in TASK_NAMES:
        raise InputError(where, "task", f"unknown task {spec['task']!r}; known: {', '.join(TASK_NAMES)}")
    ds = open_dataset(spec["dataset"])
    if ds.task != spec["task"]:
        raise InputError(str(spec["dataset"]), "task", f"is a {ds.task} dataset, the oracle spec says {spec['task']}")
    split = split_episodes(ds.num_episodes, seed=int(spec.get("split_seed", 0)))
    info = ModelInfo(kind="oracle", name=oracle_name(spec), task=ds.task, resolution=None, norm=ds.norm_stats(split.train),
                     latent_dim=oracle_latent_dim(ds.task, spec.get("cost")), block_dim=FRAMESKIP * ds.raw_action_dim,
                     dataset_fingerprint=str(ds.attrs.get("fingerprint")))
    return ds, info


def oracle_name(spec: dict) -> str:
    """``oracle``, or ``noisy_oracle(sigma=2)`` for a spec with a sigma."""
    return "oracle" if spec.get("sigma") is None else f"noisy_oracle(sigma={float(spec['sigma']):g})"


def _instance_info(spec: dict) -> ModelInfo:
    model = spec["model"]
    return ModelInfo(kind="instance", name=type(model).__name__, task=str(spec["task"]),
                     resolution=getattr(model, "resolution", None), norm=spec["norm"],
                     latent_dim=int(model.latent_dim), block_dim=int(model.block_dim))


def model_info(spec: dict, where: str = "model") -> ModelInfo:
    """What a spec names, read without building the model (for checks before any worker starts)."""
    spec = check_spec(spec, where)
    if spec["kind"] == "checkpoint":
        from dalewm.model.checkpoint import load_checkpoint

        return _checkpoint_info(load_checkpoint(spec["path"]))
    if spec["kind"] == "oracle":
        return _oracle_info(spec, where)[1]
    return _instance_info(spec)


def load_world_model(spec: dict, device="cpu", where: str = "model") -> tuple[WorldModel, ModelInfo]:
    """Build the world model a spec names on ``device`` (the oracle always runs on the CPU)."""
    spec = check_spec(spec, where)
    if spec["kind"] == "checkpoint":
        from dalewm.model.checkpoint import load_checkpoint

        ckpt = load_checkpoint(spec["path"])
        return ckpt.world_model(device), _checkpoint_info(ckpt)
    if spec["kind"] == "oracle":
        from dalewm.planning.oracle import OracleWorldModel

        from dalewm.planning.noisy_oracle import NoisyOracleWorldModel

        ds, info = _oracle_info(spec, where)
        try:
            if spec.get("sigma") is None:
                model = OracleWorldModel(info.task, ds.resolution, info.norm, cost=spec.get("cost"))
            else:
                model = NoisyOracleWorldModel(info.task, ds.resolution, info.norm, float(spec["sigma"]),
                                              int(spec.get("noise_seed", 0)), cost=spec.get("cost"))
        except ValueError as exc:
            raise InputError(where, "sigma" if "sigma" in str(exc) else "cost", str(exc)) from exc
        return model, info
    return spec["model"], _instance_info(spec)  # used as built, on its own device
