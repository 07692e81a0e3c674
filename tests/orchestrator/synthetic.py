"""A store filled with StageResults built in the test: isolates the store, queries and report from the
science (the numbers are arbitrary but deterministic, shaped like the real stages).

Several training seeds, each with its own offset (``SEED_EFFECT``), so that the across-seed tests and
the per-unit tests differ; within a seed, each arm has its own noise on the same units.
"""

from __future__ import annotations

import zlib

import numpy as np

from dalewm.diagnostics.real_cost import real_cost_stage
from dalewm.results import PerUnit, StageResult
from orchestrator.store import DONE, JobRecord, ResultStore, now, provenance
from orchestrator.job_graph import expand
from orchestrator.sweep import parse_sweep

SWEEP = {
    "name": "synth", "task": "pusht", "preset": "tiny",
    "dataset": {"episodes": 80, "max_steps": 40},
    "variants": {"lewm": {}, "dalewm": {"beta": [0.03, 0.3]}},
    "train": {"seeds": [0, 1, 2], "epochs": 2, "checkpoints": "all"},
    "evaluate": {"episodes": 4, "seeds": [0, 1], "solver": {"samples": 16, "iterations": 2, "elites": 4}},
    "diagnostics": {"run": ["plan_real"], "plan_real_pairs": 5, "candidates": 8},
}
PAIRS = np.array([[0, 1, 25], [0, 3, 27], [1, 0, 24], [1, 2, 26], [2, 5, 29]])
SEED_EFFECT = {0: 0.0, 1: 0.15, 2: -0.1, 3: 0.05}   # training seed -> offset shared by every arm


def _rng(train_job, *salt: int) -> np.random.Generator:
    """Deterministic per (training seed, arm, salt): arms see different noise on the same units."""
    arm = zlib.crc32(repr((train_job.config.objective.variant, train_job.config.objective.beta)).encode())
    return np.random.default_rng([train_job.config.seed, arm, *salt])


def _shift(job) -> float:
    return {"lewm": 0.0, "no_sigreg": -0.2}.get(job.config.objective.variant, job.config.objective.beta)


def train_stage(job) -> StageResult:
    r = StageResult("train")
    epochs = np.arange(1, job.config.epochs + 1)
    r.add_array("epoch", ("epoch",), epochs)
    r.add_array("loss_total", ("epoch",), 1.0 / epochs + _shift(job))
    r.add_array("loss_pred", ("epoch",), 0.5 / epochs)
    r.add_metric("loss_total", 1.0 / epochs[-1], 10)
    return r


def evaluate_stage(job, train_job) -> StageResult:
    rng = _rng(train_job, job.config.epoch)
    p = 0.3 + _shift(train_job) + SEED_EFFECT[train_job.config.seed]
    return success_stage(job, rng, p)


def success_stage(job, rng: np.random.Generator, p: float) -> StageResult:
    """An evaluation stage with success drawn at rate ``p`` for the job's seeds x episodes."""
    success = (rng.random((len(job.config.seeds), job.config.episodes)) < p).astype(np.int8)
    r = StageResult("evaluate")
    r.add_array("eval_seed", ("eval_seed",), np.asarray(job.config.seeds))
    r.add_array("success", ("eval_seed", "episode"), success)
    r.add_metric("online_success", 100.0 * success.mean(), success.size, PerUnit("success", scale=100.0))
    r.attrs["eval_seeds"] = list(job.config.seeds)
    return r


REFERENCE_SUCCESS = {"oracle": 0.9, "greedy": 0.5, "random": 0.05}


def reference_stage(job) -> StageResult:
    """A reference's evaluation: no training seed, no epoch, the same episodes as the variants."""
    name = job.config.reference
    rng = np.random.default_rng([zlib.crc32(name.encode()), 7])
    return success_stage(job, rng, REFERENCE_SUCCESS[name])


def plan_real_stage(job, train_job, undefined: int | None = None, real_cost: str = "paper") -> StageResult:
    """``plan_real`` (or ``plan_real.pose``: against the pose cost, other numbers on the same pairs)."""
    pose = real_cost == "pose"
    rng = _rng(train_job, 100 + 50 * pose, job.config.epoch)
    rho = np.clip(rng.normal(0.2 + 0.4 * pose, 0.1, len(PAIRS)) + _shift(train_job)
                  + SEED_EFFECT[train_job.config.seed], -1, 1)
    if undefined is not None:
        rho[undefined] = np.nan
    r = real_cost_stage("plan_real", real_cost)
    r.add_array("pairs", ("pair", "pair_field"), PAIRS)
    r.add_array("spearman", ("pair",), rho)
    r.add_array("real_distinct", ("pair",), np.full(len(PAIRS), 1 if job.config.task == "cube" else 8))
    r.add_array("latent_cost", ("pair", "candidate"), rng.random((len(PAIRS), 8)))
    ok = np.isfinite(rho)
    r.add_metric("plan_real_spearman", rho[ok].mean(), int(ok.sum()), PerUnit("spearman"))
    r.attrs["settings"] = {"candidates": 8}
    if pose:  # PushT's agent-only ceiling: the same population ranked by the agent's distance alone
        agent = np.full(len(PAIRS), 0.9)
        r.add_array("agent_only_spearman", ("pair",), agent)
        r.add_metric("plan_real_spearman_agent_only", 0.9, len(PAIRS), PerUnit("agent_only_spearman"))
    return r


def margin_stage(job, train_job, real_cost: str = "paper") -> StageResult:
    rng = _rng(train_job, 300 + 50 * (real_cost == "pose"), job.config.epoch)
    r = real_cost_stage("margin", real_cost)
    r.add_array("pairs", ("pair", "pair_field"), PAIRS)
    for name, centre in (("p", 0.6), ("kappa", 1.0), ("tau_a", 0.3)):
        values = rng.normal(centre + _shift(train_job), 0.05, len(PAIRS))
        r.add_array(name, ("pair",), values)
        r.add_metric(f"margin_{name}", values.mean(), len(values), PerUnit(name))
    return r


def cost_range_stage(train_job) -> StageResult:
    ratio = np.full(len(PAIRS), 1.005 if train_job.config.objective.variant == "no_sigreg" else 4.0)
    r = StageResult("cost_range_ratio")
    r.add_array("pairs", ("pair", "pair_field"), PAIRS)
    r.add_array("ratio", ("pair",), ratio)
    r.add_metric("cost_range_ratio", ratio.mean(), len(ratio), PerUnit("ratio"))
    return r


def write_jobs(store_dir, sweep: dict, source: str, stages_of) -> tuple[ResultStore, object]:
    """Write every job of ``sweep`` as done with the stages ``stages_of(job, by_id)`` returns."""
    graph = expand(parse_sweep(dict(sweep), source))
    store = ResultStore(store_dir, writable=True)
    store.create()
    store.write_sweep(graph, sweep, source)
    by = graph.by_id()
    for job in graph.jobs:
        store.writer.add(JobRecord(job.id, job.kind, job.label, job.config.to_dict(), list(job.deps), DONE, now(), now(), 0.1,
                            provenance=provenance()), stages_of(job, by))
    store.writer.flush()
    return store, graph


def fill(store_dir, undefined_in_lewm: int | None = None, sweep: dict = SWEEP,
         pose: bool = False, extra=None) -> tuple[ResultStore, object]:
    """Write every job of the synthetic sweep as done, with the stages above; with ``pose`` a diagnose
    job also stores plan_real.pose and margin / margin.pose (PushT's second real cost); ``extra(job,
    train_job)`` returns more stages for every diagnose job."""
    def stages_of(job, by):
        stages = []
        if job.kind == "train":
            stages = [train_stage(job)]
        elif job.kind == "evaluate" and job.config.is_reference:
            stages = [reference_stage(job)]
        elif job.kind == "evaluate":
            stages = [evaluate_stage(job, by[job.config.train])]
        elif job.kind == "diagnose":
            t = by[job.config.train]
            und = undefined_in_lewm if t.config.objective.variant == "lewm" else None
            stages = [plan_real_stage(job, t, und), cost_range_stage(t)]
            if pose:
                stages += [plan_real_stage(job, t, real_cost="pose"), margin_stage(job, t),
                           margin_stage(job, t, "pose")]
            stages += list(extra(job, t)) if extra else []
        return stages

    return write_jobs(store_dir, sweep, "synth.yaml", stages_of)
