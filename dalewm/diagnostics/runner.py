"""Run a set of diagnostics for one model on one task's held-out split, sharing the expensive parts.

``run_suite`` is the one code path: it takes a ModelAccess and a RealWorld (``dalewm.diagnostics
.access``), so it runs in-process (``run_local``: a WorldModel and a local task) and through Ray
(``workers.diagnostics``: the model server and simulation workers) alike. plan_real, margin and
cost_range_ratio share one scored random population (the plan_real pairs); cem_stage and
elite_geometry share one set of CEM runs (the cem_stage pairs); probes and disp_action_spearman share
the encodings of the held-out frames. Each diagnostic returns one StageResult named after it;
plan_real, cem_stage and margin return one per real cost of the task (``plan_real`` for the paper's,
``plan_real.pose`` for PushT's pose cost: ``dalewm.diagnostics.real_cost``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from dalewm.data.dataset import Dataset, split_episodes
from dalewm.data.episodes import select_start_goals
from dalewm.data.normalization import ActionNormalizer, NormStats
from dalewm.diagnostics.access import LocalModel, LocalRealWorld, ModelAccess, RealWorld
from dalewm.diagnostics.cem_stage import cem_stage_result, run_cem_stage
from dalewm.diagnostics.config import DIAGNOSTICS, DiagnosticsConfig
from dalewm.diagnostics.cost_range import cost_range_result
from dalewm.diagnostics.disp_action import disp_action_result
from dalewm.diagnostics.geometry import elite_geometry_result
from dalewm.diagnostics.margin import margin_result
from dalewm.diagnostics.pairs import load_pairs
from dalewm.diagnostics.plan_real import plan_real_result, score_population
from dalewm.diagnostics.probe_targets import state_targets
from dalewm.diagnostics.probes import perfect_encoder_scores, probes_result, run_probes
from dalewm.diagnostics.real_cost import diagnostic_of
from dalewm.diagnostics.transitions import encode_rows, held_out_transitions
from dalewm.envs import make
from dalewm.errors import InputError
from dalewm.planning.model_spec import ModelInfo, load_world_model
from dalewm.planning.protocol import WorldModel
from dalewm.results import StageResult
from dalewm.version import code_version

PROBE_GOAL_OFFSET = 15  # the clip-final frame: goal 15 raw steps ahead (training's goal-action target)

Progress = Callable[[str, int, int], None]
"""progress(stage, done, total): pairs done for plan_real / cem_stage, frames encoded for the probes."""


@dataclass(frozen=True)
class Subject:
    """What is measured: a dataset's held-out episodes, with the model's action statistics."""

    ds: Dataset
    val_episodes: np.ndarray   # held-out episodes (the model's validation split)
    norm: NormStats            # the model's training-split statistics (its z-scoring of actions)
    action_low: np.ndarray     # the task's action box (raw actions are clipped to it)
    action_high: np.ndarray
    model_name: str            # 'oracle', or the checkpoint's path / variant, for the attrs

    @property
    def normalizer(self) -> ActionNormalizer:
        return ActionNormalizer(np.asarray(self.norm.action_mean), np.asarray(self.norm.action_std),
                                np.asarray(self.action_low, dtype=np.float64),
                                np.asarray(self.action_high, dtype=np.float64))


def check_which(which: Sequence[str]) -> tuple[str, ...]:
    """The requested diagnostics in canonical order; ValueError for an unknown name or an empty list."""
    names = [w.strip() for w in which if w.strip()]
    unknown = sorted(set(names) - set(DIAGNOSTICS))
    if unknown:
        raise ValueError(f"unknown diagnostic(s) {', '.join(unknown)}; known: {', '.join(DIAGNOSTICS)}")
    if not names:
        raise ValueError("no diagnostic requested")
    return tuple(d for d in DIAGNOSTICS if d in names)


def _stage_progress(progress: Progress | None, stage: str, total: int):
    if progress is None:
        return None
    progress(stage, 0, total)
    return lambda done: progress(stage, done, total)


POPULATION_DIAGNOSTICS = ("plan_real", "margin", "cost_range_ratio")
CEM_DIAGNOSTICS = ("cem_stage", "elite_geometry")


def pair_sets(which: Sequence[str], cfg: DiagnosticsConfig) -> list[tuple[str, str, int]]:
    """(selection purpose, DiagnosticsConfig field, pairs) of every pair set that ``which`` draws: one
    unit per trajectory each."""
    out = []
    if any(w in which for w in POPULATION_DIAGNOSTICS):
        out.append(("plan_real", "plan_real_pairs", cfg.plan_real_pairs))
    if any(w in which for w in CEM_DIAGNOSTICS):
        out.append(("cem_stage", "cem_pairs", cfg.cem_pairs))
    return out


def check_pair_sets(which: Sequence[str], ds: Dataset, episodes: np.ndarray, cfg: DiagnosticsConfig) -> None:
    """A ValueError saying how many trajectories exist and are needed when a pair set cannot be drawn."""
    for purpose, _, n in pair_sets(which, cfg):
        select_start_goals(ds, episodes, n, cfg.seed, purpose)


def _population_diagnostics(which, model, real, subject, cfg, progress, out) -> None:
    """plan_real, margin and cost_range_ratio from one scored random population of the plan_real pairs."""
    pairs = load_pairs(subject.ds, subject.val_episodes, cfg.plan_real_pairs, cfg.seed, "plan_real")
    pop = score_population(model, real, subject.normalizer, pairs, cfg,
                           _stage_progress(progress, "plan_real", len(pairs)))
    for name in pop.real_costs:
        if "plan_real" in which:
            res = plan_real_result(pop, cfg, name)
            out[res.stage] = res
        if "margin" in which:
            res = margin_result(pop.latent_cost, pop.real_costs[name], pairs.as_array(), cfg.real_tie_tolerance, name)
            out[res.stage] = res
    if "cost_range_ratio" in which:
        out["cost_range_ratio"] = cost_range_result(pop.latent_cost, pairs.as_array())


def _cem_diagnostics(which, model, real, subject, cfg, progress, out) -> None:
    """cem_stage and elite_geometry from one set of CEM runs on the cem_stage pairs."""
    pairs = load_pairs(subject.ds, subject.val_episodes, cfg.cem_pairs, cfg.seed, "cem_stage")
    runs = run_cem_stage(model, real, subject.normalizer, pairs, cfg,
                         _stage_progress(progress, "cem_stage", len(pairs)))
    if "cem_stage" in which:
        for name in runs.real_costs:
            res = cem_stage_result(runs, cfg, name)
            out[res.stage] = res
    if "elite_geometry" in which:
        latents = np.stack([p.elite_latents for p in runs.plans])
        out["elite_geometry"] = elite_geometry_result(latents, runs.elite_task_state, subject.norm.task_state_std,
                                                      pairs.as_array())


def _encoding_diagnostics(which, model, subject, cfg, progress, out) -> None:
    """probes and disp_action_spearman from the encoder latents of held-out frames (each encoded once)."""
    ds, sets = subject.ds, {}
    if "probes" in which:
        sets["probes"] = held_out_transitions(ds, subject.val_episodes, subject.norm, seed=cfg.seed,
                                              max_count=cfg.probe_max_transitions, goal_offset=PROBE_GOAL_OFFSET)
    if "disp_action_spearman" in which:
        sets["disp_action_spearman"] = held_out_transitions(ds, subject.val_episodes, subject.norm, seed=cfg.seed,
                                                            max_count=cfg.disp_max_transitions)
    rows = [r for tr in sets.values() for r in (tr.rows, tr.next_rows, tr.goal_rows) if r is not None]
    unique = np.unique(np.concatenate(rows))
    encoded = None if progress is None else (lambda done, total: progress("encode", done, total))
    z_all = encode_rows(ds, unique, model.encode, progress=encoded)

    def z(r: np.ndarray) -> np.ndarray:
        return z_all[np.searchsorted(unique, r)]

    if "probes" in sets:
        tr = sets["probes"]
        targets = state_targets(ds.task, ds.task_state.shape[1])
        kw = dict(seed=cfg.seed, targets=targets, test_fraction=cfg.probe_test_fraction, l2=cfg.probe_l2)
        scores = run_probes(tr, z(tr.rows), z(tr.next_rows), z(tr.goal_rows), **kw)
        ceiling = perfect_encoder_scores(tr, ds.task_state[tr.next_rows], ds.task_state[tr.goal_rows], **kw)
        out["probes"] = probes_result(scores, tr, targets, ceiling)
    if "disp_action_spearman" in sets:
        tr = sets["disp_action_spearman"]
        out["disp_action_spearman"] = disp_action_result(tr, z(tr.rows), z(tr.next_rows))


def run_suite(which: Sequence[str], model: ModelAccess, real: RealWorld, subject: Subject,
              cfg: DiagnosticsConfig = DiagnosticsConfig(), progress: Progress | None = None) -> dict[str, StageResult]:
    """Run the ``which`` diagnostics; returns {stage name: StageResult} in canonical order (a diagnostic's
    real costs in the task's order, ``paper`` first, as named by ``real_cost_stage``)."""
    which = set(check_which(which))
    out: dict[str, StageResult] = {}
    if which & set(POPULATION_DIAGNOSTICS):
        _population_diagnostics(which, model, real, subject, cfg, progress, out)
    if which & set(CEM_DIAGNOSTICS):
        _cem_diagnostics(which, model, real, subject, cfg, progress, out)
    if which & {"probes", "disp_action_spearman"}:
        _encoding_diagnostics(which, model, subject, cfg, progress, out)
    attrs = {"task": subject.ds.task, "dataset": subject.ds.identity(), "model": subject.model_name,
             "config": cfg.to_dict(), "val_episodes": int(len(subject.val_episodes)), "code_version": code_version()}
    for result in out.values():
        result.attrs.update(attrs)
    costs = tuple(real.real_costs)

    def order(stage: str) -> tuple[int, int]:
        diagnostic, real_cost = diagnostic_of(out[stage])
        return DIAGNOSTICS.index(diagnostic), costs.index(real_cost) if real_cost in costs else -1
    return {name: out[name] for name in sorted(out, key=order)}


def run_local(which: Sequence[str], model: WorldModel, task, subject: Subject,
              cfg: DiagnosticsConfig = DiagnosticsConfig(), progress: Progress | None = None) -> dict[str, StageResult]:
    """``run_suite`` in-process: latent costs and plans from ``model``, real rollouts on ``task``."""
    return run_suite(which, LocalModel(model), LocalRealWorld(task), subject, cfg, progress)


def held_out_episodes(ds: Dataset, split: dict | None = None) -> np.ndarray:
    """The model's validation episodes: those stored with its checkpoint, else the default split (seed 0)."""
    if split and split.get("val") is not None:
        val = np.asarray(split["val"], dtype=np.int64)
        if len(val) and (val.min() < 0 or val.max() >= ds.num_episodes):
            raise InputError(str(ds.path), "split", f"the model's validation episodes do not fit this dataset "
                                                    f"({ds.num_episodes} episodes)")
        return val
    return split_episodes(ds.num_episodes, seed=int((split or {}).get("seed", 0))).val


def subject_for(ds: Dataset, info: ModelInfo, task, split_seed: int = 0) -> Subject:
    """What a model (described by its ModelInfo) is measured on, or an InputError if it does not fit ``ds``.

    The task must match; a checkpoint must have been trained on this very dataset (same fingerprint:
    its recorded validation split is what is held out) at this resolution. A model without a recorded
    split (the oracle) is measured on the dataset's split drawn with ``split_seed``.
    """
    where = str(ds.path)
    if info.task != ds.task:
        raise InputError(where, "task", f"is a {ds.task} dataset, the model is a {info.task} model")
    if info.resolution is not None and int(info.resolution) != ds.resolution:
        raise InputError(where, "resolution", f"frames are {ds.resolution}px, the model encodes {info.resolution}px")
    fingerprint = str(ds.attrs.get("fingerprint"))
    if info.dataset_fingerprint and info.dataset_fingerprint != fingerprint:
        raise InputError(where, "fingerprint", f"the model was trained on another dataset "
                                               f"({info.dataset_fingerprint}, this is {fingerprint})")
    if info.block_dim != 5 * ds.raw_action_dim:
        raise InputError(where, "action", f"{ds.raw_action_dim}-D raw actions do not fit the model's "
                                          f"{info.block_dim}-D action blocks")
    split = info.split if info.split else {"seed": int(split_seed)}
    return Subject(ds, held_out_episodes(ds, split), info.norm, np.asarray(task.action_low),
                   np.asarray(task.action_high), info.name)


def run_local_spec(which: Sequence[str], spec: dict, ds: Dataset, cfg: DiagnosticsConfig = DiagnosticsConfig(),
                   progress: Progress | None = None) -> dict[str, StageResult]:
    """``run_local`` for a model spec ({'kind': 'checkpoint', 'path': ...} or {'kind': 'oracle', ...})."""
    model, info = load_world_model(spec, "cpu")
    task = make(ds.task, resolution=ds.resolution)
    try:
        subject = subject_for(ds, info, task, int(spec.get("split_seed", 0)))
        return run_local(which, model, task, subject, cfg, progress)
    finally:
        task.close()
        close = getattr(model, "close", None)
        if close:
            close()
