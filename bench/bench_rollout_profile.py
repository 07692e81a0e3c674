"""Where the planner's model rollout spends one CPU thread, and what torch.compile and bf16 make of it.

Why: on a CPU a paper-sized CEM plan takes tens of seconds, nearly all of it in the predictor
rollout that scores the candidates (``LeWorldModel.rollout``, H = 5 blocks, 300 candidates per
model call, the CPU layout of ``dalewm.planning.model_cost``). Before tuning it we need to know
where its time goes, and whether the two standard levers, ``torch.compile`` (inductor, which fuses
the elementwise work between the matmuls) and bf16 autocast, pay on this CPU without changing the
plans.

1. Profile (``torch.profiler``, one thread, float32 eager): self time per op, grouped into matmuls,
   the attention kernel, the attention's reshapes and KV-cache concatenations, LayerNorm + adaLN
   modulation, GELU, other elementwise work and the time between ops (Python); and per phase of the
   rollout (action modulations, computed once; the steps that append one token against cached
   keys; the steps whose window has slid and is re-run; the output projector). Phases and the
   adaLN ``_modulate`` calls are marked with ``record_function`` wrappers put on the model for the
   profile only. The whole-window definition (``rollout_reference``, the LeWM-style loop that re-runs
   the window at every step) and bf16 autocast are profiled the same way; the compiled rollout
   without the phase ranges (patching the model would make dynamo compile it again).
2. Throughput: candidates per second of each variant, timed round-robin in this process (every
   round times every variant once, so each round's pair sees the same machine load), as the median
   of the per-round ratios to float32 eager and as the share of this core's float32 matmul rate
   (a 2048^3 ``torch.matmul`` measured right before and after, their mean, as in
   bench/bench_planner.py). The FLOPs are ``FlopCounterMode``'s count of the eager rollout with the
   same algorithm. Rates are per CPU second of this process, which moves less than wall time on a
   shared machine; wall rates are printed too.
3. Agreement with float32 eager: the cost vectors of the first CEM population of a few seeded
   requests (max |difference|, the same relative to the costs' spread, Spearman rank agreement,
   the same argmin, the same elites in the same order), and the whole CEM plan of each request.

An untrained LeWM's AdaLN-zero modulations are zero, so every predictor block is the identity and the
costs would hardly depend on the predictor; the modulation layers get PyTorch's default Linear
initialisation (seeded) so that the agreement checks are not vacuous. The work is the same either way.

If ``torch.compile`` fails (no C++ compiler, an unsupported op...), its rows say why and the run goes
on. Compiling is not free: inductor generates and builds C++ kernels on first call (minutes on a busy
2-core machine with a cold cache; its on-disk cache makes later runs much faster), and it compiles
again for every new batch shape.

Run: ``python bench/bench_rollout_profile.py`` (paper preset, a few minutes on 2 cores, most of it
bf16 and the compile); it writes ``bench/results/bench_rollout_profile.json``. ``--quick`` for a smoke
run (with ``--results`` elsewhere); ``--preset tiny --compile-backend aot_eager`` traces with dynamo
without building kernels (the test does).
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import functools
import json
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # bench_planner's helpers

from results_file import add_results_argument, write_results  # noqa: E402


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--preset", default="paper")
    p.add_argument("--samples", type=int, default=300, help="candidates per model call (CEM samples)")
    p.add_argument("--horizon", type=int, default=5)
    p.add_argument("--reps", type=int, default=10, help="timed rounds (every variant once per round)")
    p.add_argument("--profile-reps", type=int, default=2, help="rollouts per profile")
    p.add_argument("--requests", type=int, default=3, help="seeded CEM requests for the agreement checks")
    p.add_argument("--iterations", type=int, default=3, help="CEM iterations per agreement plan")
    p.add_argument("--elites", type=int, default=30)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--compile-backend", default="inductor",
                   help="torch.compile backend (inductor; aot_eager traces without building kernels; none: skip)")
    p.add_argument("--no-bf16", action="store_true", help="skip the bf16 autocast variant")
    p.add_argument("--quick", action="store_true", help="smoke run: 64 samples, 2 rounds, 1 request of 2 iterations")
    p.add_argument("--json", default=None, help="also write every figure to this JSON file")
    add_results_argument(p)
    args = p.parse_args(argv)
    if args.quick:
        args.samples, args.reps, args.profile_reps = min(args.samples, 64), 2, 1
        args.requests, args.iterations, args.elites = 1, 2, min(args.elites, 8)
    return args


ARGS = parse_args() if __name__ == "__main__" else None
if ARGS is not None:
    for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[_var] = str(ARGS.threads)
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # see bench/bench_planner.py

import numpy as np  # noqa: E402
import dalewm  # noqa: E402,F401  - chooses the matmul path (dalewm/numerics.py) before torch loads
import torch  # noqa: E402
from torch.profiler import ProfilerActivity, profile, record_function  # noqa: E402
from torch.utils.flop_counter import FlopCounterMode  # noqa: E402

import dalewm.model.predictor as predictor_module  # noqa: E402
from bench_planner import build_model, make_requests, matmul_rate  # noqa: E402
from dalewm.diagnostics.ranks import spearman  # noqa: E402
from dalewm.observations import Observations  # noqa: E402
from dalewm.planning.cem import CEMConfig, cem  # noqa: E402
from dalewm.planning.model_cost import context_grouped, encode_grouped, goal_cost  # noqa: E402
from dalewm.planning.projection import projector  # noqa: E402

BASE = "eager"
GLUE = "rollout glue (checks, stacking)"
LABEL = "bench:"  # prefix of this benchmark's record_function ranges
MATMUL_OPS = {"aten::mm", "aten::addmm", "aten::bmm", "aten::baddbmm", "aten::matmul", "aten::linear"}
NORM_OPS = {"aten::layer_norm", "aten::native_layer_norm"}
CATEGORIES = ("matmul", "attention kernel", "attention glue", "LayerNorm + adaLN", "GELU", "other ops",
              "between ops")
CATEGORY_NOTES = {
    "matmul": "aten::mm/addmm/bmm/linear outside the attention kernel",
    "attention kernel": "scaled_dot_product_attention and everything under it",
    "attention glue": "q/k/v views, KV-cache cat, output reshape copies",
    "LayerNorm + adaLN": "layer_norm and the x * (1 + scale) + shift modulation",
    "GELU": "the MLP's and the projector's GELU",
    "other ops": "residuals, gates, SiLU, BatchNorm, chunk/stack/copies",
    "between ops": "Python and dispatch (compiled: also inductor's fused C++ kernels, not profiler ops)",
}


# -- variants --------------------------------------------------------------------------------------------

def compile_rollout(fn, backend: str, example: tuple) -> tuple:
    """``torch.compile(fn)`` and its first call (which builds it): (compiled, seconds, None), or
    (None, None, reason) when compiling fails, so the run reports the reason instead of crashing."""
    try:
        compiled = torch.compile(fn, backend=backend, dynamic=False)
        start = time.perf_counter()
        with torch.inference_mode():
            compiled(*example)
        return compiled, time.perf_counter() - start, None
    except Exception as exc:  # noqa: BLE001 - any failure of the compiler stack is the finding
        lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
        return None, None, f"{type(exc).__name__}: {' | '.join(lines[:4])}"[:600]


def bf16_autocast(fn):
    """``fn`` under CPU bf16 autocast (matmuls and attention in bf16), float32 out."""
    @functools.wraps(fn)
    def run(z0, actions):
        with torch.autocast("cpu", dtype=torch.bfloat16):
            out = fn(z0, actions)
        return out.float()
    return run


def sdpa_math(fn):
    """``fn`` with scaled_dot_product_attention on its math backend (plain bmm + softmax)."""
    from torch.nn.attention import SDPBackend, sdpa_kernel

    @functools.wraps(fn)
    def run(z0, actions):
        with sdpa_kernel(SDPBackend.MATH):
            return fn(z0, actions)
    return run


def build_variants(core, args, example) -> tuple[dict, dict]:
    """name -> (rollout function, FLOP key, description); failures: name -> reason."""
    v = {BASE: (core.rollout, "model", "float32 eager, the model's rollout (cached keys)"),
         "window": (core.rollout_reference, "window", "float32 eager, whole window at every step (LeWM-style)"),
         "sdpa_math": (sdpa_math(core.rollout), "model", "float32 eager, SDPA math backend")}
    failed, compile_s = {}, {}
    if not args.no_bf16:
        v["bf16"] = (bf16_autocast(core.rollout), "model", "bf16 autocast, eager")
    if args.compile_backend != "none":
        name = "compiled"
        desc = f"float32, torch.compile({args.compile_backend}) of the whole rollout"
        compiled, seconds, reason = compile_rollout(core.rollout, args.compile_backend, example)
        if compiled is None:
            failed[name] = (desc, reason)
        else:
            v[name] = (compiled, "model", desc)
            compile_s[name] = seconds
    return v, {"failed": failed, "compile_s": compile_s}


# -- profile ---------------------------------------------------------------------------------------------

def _labelled(fn, name):
    @functools.wraps(fn)
    def run(*a, **k):
        with record_function(LABEL + name):
            return fn(*a, **k)
    return run


@contextlib.contextmanager
def phase_labels(core, horizon: int):
    """Mark the rollout's phases, attention calls and adaLN modulations with record_function ranges
    (instance attributes on the model and the predictor module's ``_modulate``; removed afterwards)."""
    hist = core.cfg.history
    grow = f"steps 0-{min(hist, horizon) - 1}: new token vs cached keys"
    slide = f"steps {hist}-{horizon - 1}: window re-run" if horizon > hist else None
    targets = [(core.action_encoder, "forward", "action encoder + modulations"),
               (core.predictor, "modulations", "action encoder + modulations"),
               (core.predictor, "extend", grow),
               (core.predictor, "forward", "whole window (reference)"),
               (core.pred_projector, "forward", "output projector")]
    if slide:
        targets.append((core.predictor, "last", slide))
    targets += [(block.attn, "attend", "attend") for block in core.predictor.blocks]
    for obj, attr, name in targets:
        setattr(obj, attr, _labelled(getattr(obj, attr), ("phase:" if attr != "attend" else "") + name))
    original = predictor_module._modulate
    predictor_module._modulate = _labelled(original, "modulate")
    try:
        yield
    finally:
        predictor_module._modulate = original
        for obj, attr, _ in targets:
            if attr in obj.__dict__:
                delattr(obj, attr)


def _category(ev, ancestors: list[str]) -> str:
    if any("scaled_dot_product" in n for n in [ev.name] + ancestors):  # also the kernel a compiled graph calls
        return "attention kernel"
    if not ev.name.startswith("aten::"):  # a range (ours, or the compiled graph's): time between its ops
        return "between ops"
    if ev.name in MATMUL_OPS:
        return "matmul"
    if ev.name in NORM_OPS or LABEL + "modulate" in ancestors:
        return "LayerNorm + adaLN"
    if ev.name == "aten::gelu":
        return "GELU"
    if LABEL + "attend" in ancestors:
        return "attention glue"
    return "other ops"


def profile_rollout(core, fn, z0, actions, reps: int, horizon: int, labels: bool = True) -> dict:
    """Self time per category and per phase (ms per rollout, shares of the profiled rollout).

    ``labels=False`` for a compiled rollout: patching the model would make dynamo compile it again."""
    with torch.inference_mode():
        fn(z0, actions)  # warm
        with phase_labels(core, horizon) if labels else contextlib.nullcontext(), \
                profile(activities=[ProfilerActivity.CPU]) as prof:
            for _ in range(reps):
                with record_function(LABEL + "phase:" + GLUE):
                    fn(z0, actions)
    cats, phases, cat_phase, ops, total = {}, {}, {}, {}, 0.0
    for ev in prof.events():
        ancestors, p = [], ev.cpu_parent
        while p is not None:
            ancestors.append(p.name)
            p = p.cpu_parent
        if not ancestors and ev.name != LABEL + "phase:" + GLUE:
            continue  # profiler bookkeeping outside the rollouts
        phase = next((n for n in [ev.name] + ancestors if n.startswith(LABEL + "phase:")), LABEL + "phase:" + GLUE)
        phase = phase[len(LABEL + "phase:"):]
        t = ev.self_cpu_time_total / 1e3 / reps  # ms per rollout
        c = _category(ev, ancestors)
        cats[c] = cats.get(c, 0.0) + t
        phases[phase] = phases.get(phase, 0.0) + t
        cat_phase.setdefault(phase, {}).setdefault(c, 0.0)
        cat_phase[phase][c] += t
        op = ev.name if ev.name.startswith("aten::") else "(ranges)"
        ops.setdefault(c, {}).setdefault(op, 0.0)
        ops[c][op] += t
        total += t
    top = {c: dict(sorted(v.items(), key=lambda kv: -kv[1])[:4]) for c, v in ops.items()}
    return {"ms_per_rollout": total, "categories_ms": cats, "phases_ms": phases, "phase_categories_ms": cat_phase,
            "top_ops_ms": top}


# -- timing and agreement ----------------------------------------------------------------------------------

def flops_per_candidate(fn, latent_dim: int, block_dim: int, horizon: int, n: int = 16) -> float:
    z0, actions = torch.zeros(n, latent_dim), torch.zeros(n, horizon, block_dim)
    with torch.inference_mode(), FlopCounterMode(display=False) as counter:
        fn(z0, actions)
    return counter.get_total_flops() / n


def time_variants(variants: dict, z0, actions, reps: int) -> dict:
    """Round-robin timing: per variant the median wall and CPU seconds per call, the per-round ratios
    of the baseline's CPU time to its own and their median (each round's pair saw the same load; the
    median resists the rounds that other load, a hypervisor's included, slowed down), and its
    output's max |difference| to the baseline's."""
    wall = {k: [] for k in variants}
    cpu = {k: [] for k in variants}
    with torch.inference_mode():
        ref = variants[BASE][0](z0, actions)
        diff = {k: float((fn(z0, actions) - ref).abs().max()) for k, (fn, _, _) in variants.items()}  # also warms
        for _ in range(reps):
            for k, (fn, _, _) in variants.items():
                w, c = time.perf_counter(), time.process_time()
                fn(z0, actions)
                wall[k].append(time.perf_counter() - w)
                cpu[k].append(time.process_time() - c)
    return {k: {"wall_s": statistics.median(wall[k]), "cpu_s": statistics.median(cpu[k]),
                "x_eager": statistics.median(b / max(1e-12, t) for b, t in zip(cpu[BASE], cpu[k])),
                "x_eager_rounds": [b / max(1e-12, t) for b, t in zip(cpu[BASE], cpu[k])],
                "cpu_s_rounds": cpu[k], "max_abs_latent_diff": diff[k]} for k in variants}


def bf16_matmul_rate(n: int = 1024, reps: int = 2) -> tuple[float, float]:
    """FLOP per wall and per CPU second of a bf16 n x n matmul: what bf16 autocast can reach here."""
    a, b = torch.randn(n, n, dtype=torch.bfloat16), torch.randn(n, n, dtype=torch.bfloat16)
    a @ b
    w, c = time.perf_counter(), time.process_time()
    for _ in range(reps):
        a @ b
    flops = reps * 2.0 * n ** 3
    return flops / (time.perf_counter() - w), flops / max(1e-9, time.process_time() - c)


def variant_model(lwm, fn):
    """The planner's model (shared weights) rolling out with ``fn``."""
    out = copy.copy(lwm)
    out.model = copy.copy(lwm.model)
    out.model.rollout = fn
    return out


def agreement(lwm, variants: dict, args) -> dict:
    """Per variant and seeded request: how its first-population costs and its CEM plan compare
    with float32 eager (one request per model call, candidates projected onto the action box)."""
    cfg = CEMConfig(samples=args.samples, iterations=args.iterations, elites=min(args.elites, args.samples),
                    horizon=args.horizon)
    reqs = make_requests(args.requests, lwm.resolution, cfg)
    with torch.inference_mode():
        starts = Observations.concat([r.start for r in reqs])
        goals = Observations.concat([r.goal for r in reqs])
        context, goal = context_grouped(lwm, starts, 1), encode_grouped(lwm, goals, 1)
        project = projector([r.normalizer for r in reqs], lwm.device)
        seeds = [r.seed for r in reqs]
        runs = {k: cem(goal_cost(variant_model(lwm, fn), context, goal, 1), seeds, lwm.block_dim, cfg,
                       snapshot_iters=[0], device=lwm.device, project=project)
                for k, (fn, _, _) in variants.items()}
    base = runs[BASE]
    b_cands, b_costs = base.snapshots[0]
    b_costs = b_costs.double().numpy()
    e = cfg.elites
    out = {}
    for k, res in runs.items():
        cands, costs = res.snapshots[0]
        assert torch.equal(cands, b_cands), "the first population does not depend on the model"
        costs = costs.double().numpy()
        d = np.abs(costs - b_costs)
        order_b, order_v = np.argsort(b_costs, 1, kind="stable"), np.argsort(costs, 1, kind="stable")
        out[k] = {
            "max_abs_cost_diff": float(d.max()),
            "max_cost_diff_over_spread": float((d.max(1) / np.maximum(b_costs.std(1), 1e-30)).max()),
            "spearman": [float(s) for s in spearman(costs, b_costs)],
            "argmin_same": int((order_b[:, 0] == order_v[:, 0]).sum()),
            "elites_same_set": int(sum(set(x) == set(y) for x, y in zip(order_b[:, :e], order_v[:, :e]))),
            "elites_same_order": int((order_b[:, :e] == order_v[:, :e]).all(1).sum()),
            "plan_identical": int(torch.all((res.plan == base.plan).reshape(len(reqs), -1), 1).sum()),
            "max_abs_plan_diff": float((res.plan - base.plan).abs().max()),
            "requests": len(reqs),
            "min_relative_cost_spread": float((b_costs.std(1) / np.abs(b_costs).mean(1)).min()),
        }
    return out


# -- report ------------------------------------------------------------------------------------------------

PHASE_KEYS = {"action encoder + modulations": "action_encoder", "new token vs cached keys": "cached_steps",
              "window re-run": "window_rerun", "output projector": "output_projector"}


def page_figures(profiles: dict, timing: dict, agree: dict, extra: dict, ref_cpu: float, bf16_mm) -> dict:
    """The figures docs/benchmarks.md shows (shares as fractions); the agreement of float32 eager with
    itself is exact by construction, so only the other variants' is recorded."""
    f = {}
    for k, prof in profiles.items():
        for c in CATEGORIES:
            key = c.lower().replace(" + ", "_").replace(" ", "_")
            f[f"share_{key}_{k}"] = prof["categories_ms"].get(c, 0.0) / prof["ms_per_rollout"]
    base = profiles[BASE]
    for phase, ms in base["phases_ms"].items():
        key = next((v for p, v in PHASE_KEYS.items() if phase.endswith(p)), None)
        if key:
            f[f"phase_share_{key}"] = ms / base["ms_per_rollout"]
        if key == "window_rerun":
            f["window_rerun_matmul_share"] = base["phase_categories_ms"][phase].get("matmul", 0.0) / ms
    for k, t in timing.items():
        f[f"cand_per_s_{k}"] = t["cand_per_s_cpu"]
        f[f"matmul_share_{k}"] = t["matmul_share_cpu"]
        if k == BASE:
            continue
        a = agree[k]
        f.update({f"x_eager_{k}": t["x_eager"], f"x_eager_lowest_{k}": min(t["x_eager_rounds"]),
                  f"x_eager_highest_{k}": max(t["x_eager_rounds"]), f"max_abs_cost_diff_{k}": a["max_abs_cost_diff"],
                  f"max_cost_diff_over_std_{k}": a["max_cost_diff_over_spread"],
                  f"spearman_lowest_{k}": min(a["spearman"]), f"argmin_same_{k}": a["argmin_same"],
                  f"elites_same_set_{k}": a["elites_same_set"], f"plan_identical_{k}": a["plan_identical"],
                  f"max_abs_plan_diff_{k}": a["max_abs_plan_diff"]})
    f["matmul_ref_gflops_cpu"] = ref_cpu / 1e9
    if bf16_mm:
        f["bf16_matmul_gflops_cpu"] = bf16_mm[1] / 1e9
        f["bf16_x_slower"] = 1 / timing["bf16"]["x_eager"]
    for k, seconds in extra["compile_s"].items():
        f[f"{k}_first_call_s"] = seconds
    return f


def _pct(x: float) -> str:
    return f"{100 * x:5.1f}%"


def main(args) -> int:
    start = time.perf_counter()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    lwm = build_model(args.preset, torch.device("cpu"))
    core = lwm.model
    g = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for block in core.predictor.blocks:  # module doc: AdaLN-zero would make every block the identity
            lin = block.modulation[-1]
            lin.weight.copy_(torch.empty_like(lin.weight).uniform_(-1, 1, generator=g) / lin.in_features ** 0.5)
            lin.bias.copy_(torch.empty_like(lin.bias).uniform_(-1, 1, generator=g) / lin.in_features ** 0.5)
    s, h = args.samples, args.horizon
    # inputs as the planner passes them (inference tensors, one start latent expanded over the candidates),
    # so that a compiled rollout is built once for the timing and the CEM runs alike
    with torch.inference_mode():
        z0 = torch.randn(1, lwm.latent_dim, generator=g).expand(s, lwm.latent_dim)
        actions = torch.randn(s, h, lwm.block_dim, generator=g).clamp(-1, 1)
    native_bf16 = bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    print(f"preset {args.preset}, torch {torch.__version__}, {torch.get_num_threads()} thread(s), CPU capability "
          f"{torch.backends.cpu.get_cpu_capability()}, oneDNN bf16 support {native_bf16}; {s} candidates per "
          f"call, horizon {h} blocks, history {core.cfg.history}")

    fpc = {"model": flops_per_candidate(core.rollout, lwm.latent_dim, lwm.block_dim, h),
           "window": flops_per_candidate(core.rollout_reference, lwm.latent_dim, lwm.block_dim, h)}
    print(f"FLOPs per candidate: {fpc['model'] / 1e9:.4f} GFLOP (model's rollout), "
          f"{fpc['window'] / 1e9:.4f} GFLOP (whole window)")

    compile_start = time.perf_counter()
    variants, extra = build_variants(core, args, (z0, actions))
    for k, seconds in extra["compile_s"].items():
        print(f"{k}: first call (compile) took {seconds:.1f} s")
    for k, (desc, reason) in extra["failed"].items():
        print(f"{k} ({desc}) FAILED, measured without it: {reason}")
    compile_total = time.perf_counter() - compile_start

    # 1. profile
    profiled = {k: variants[k] for k in (BASE, "window", "bf16", "compiled") if k in variants}
    profiles = {k: profile_rollout(core, fn, z0, actions, args.profile_reps, h, labels=k != "compiled")
                for k, (fn, _, _) in profiled.items()}
    cols = list(profiles)
    print(f"\nwhere the time goes (torch.profiler self CPU time, {args.profile_reps} rollout(s) of {s} candidates "
          f"each; share of the rollout)")
    print(f"{'category':<20} " + " ".join(f"{k:>10}" for k in cols) + "   what")
    def share(prof, key, name):
        return prof[key].get(name, 0.0) / prof["ms_per_rollout"]

    for c in CATEGORIES:
        print(f"{c:<20} " + " ".join(f"{_pct(share(profiles[k], 'categories_ms', c)):>10}" for k in cols)
              + f"   {CATEGORY_NOTES[c]}")
    print(f"{'ms per rollout':<20} " + " ".join(f"{profiles[k]['ms_per_rollout']:10.1f}" for k in cols))
    base_prof = profiles[BASE]
    for c in ("attention glue", "other ops"):
        top = base_prof["top_ops_ms"].get(c, {})
        print(f"  {BASE} {c}: " + ", ".join(f"{op} {_pct(ms / base_prof['ms_per_rollout']).strip()}"
                                          for op, ms in top.items()))
    print("\nphases of the model's rollout (float32 eager): share of the rollout; matmul and non-matmul within")
    for phase, ms in sorted(base_prof["phases_ms"].items(), key=lambda kv: -kv[1]):
        mm = base_prof["phase_categories_ms"][phase].get("matmul", 0.0)
        print(f"  {phase:<42} {_pct(ms / base_prof['ms_per_rollout'])}   matmul {_pct(mm / max(ms, 1e-12))}, "
              f"non-matmul {_pct((ms - mm) / max(ms, 1e-12))}")

    # 2. throughput
    mm_n = 1024 if args.quick else 2048  # the smoke run only checks the plumbing
    before = matmul_rate(torch.device("cpu"), n=mm_n)
    timing = time_variants(variants, z0, actions, args.reps)
    after = matmul_rate(torch.device("cpu"), n=mm_n)
    ref_wall, ref_cpu = (before[0] + after[0]) / 2, (before[1] + after[1]) / 2
    bf16_n = 256 if args.quick else 1024
    bf16_mm = bf16_matmul_rate(bf16_n) if "bf16" in variants else None
    for k, t in timing.items():
        f = fpc[variants[k][1]]
        t.update(cand_per_s_wall=s / t["wall_s"], cand_per_s_cpu=s / t["cpu_s"],
                 matmul_share_cpu=s / t["cpu_s"] * f / ref_cpu, matmul_share_wall=s / t["wall_s"] * f / ref_wall,
                 flops_per_candidate=f)
    print(f"\nthroughput, {args.reps} round(s); float32 {mm_n}^3 matmul reference {ref_cpu / 1e9:.1f} GFLOP per "
          f"CPU-s ({ref_wall / 1e9:.1f} per wall s)" + (f"; bf16 {bf16_n}^3 matmul "
                                                       f"{bf16_mm[1] / 1e9:.1f} GFLOP per CPU-s" if bf16_mm else ""))

    # 3. agreement
    agree = agreement(lwm, variants, args)
    print(f"\n{'variant':<10} {'cand/s':>8} {'(wall)':>8} {'x eager':>8} {'rounds':>11} {'of f32 mm':>9} "
          f"{'max|dz|':>9} {'max|dcost|':>10} {'/spread':>8} {'Spearman':>9} {'argmin':>7} {'elites':>7} {'plan':>6} "
          f"{'max|dplan|':>10}  what")
    for k, t in timing.items():
        a = agree[k]
        n = a["requests"]
        rounds = f"{min(t['x_eager_rounds']):.2f}-{max(t['x_eager_rounds']):.2f}"
        print(f"{k:<10} {t['cand_per_s_cpu']:8.1f} {t['cand_per_s_wall']:8.1f} {t['x_eager']:8.2f} {rounds:>11} "
              f"{_pct(t['matmul_share_cpu']):>9} {t['max_abs_latent_diff']:9.1e} {a['max_abs_cost_diff']:10.1e} "
              f"{a['max_cost_diff_over_spread']:8.1e} {min(a['spearman']):9.6f} {a['argmin_same']:>3}/{n:<3} "
              f"{a['elites_same_set']:>3}/{n:<3} {a['plan_identical']:>2}/{n:<3} {a['max_abs_plan_diff']:10.1e}  "
              f"{variants[k][2]}")
    for k, (desc, reason) in extra["failed"].items():
        print(f"{k:<10} {'failed':>8}  {desc}: {reason}")
    print(f"cand/s: median round, per CPU second ({torch.get_num_threads()} thread(s)); x eager: median of the "
          "per-round ratios to float32 eager (rounds: the lowest and highest); of f32 mm: executed FLOP/s over "
          "the float32 matmul rate; max|dz|: largest latent difference; max|dcost|, /spread (over the costs' "
          "std), Spearman (lowest over requests): the first CEM population's costs against float32 eager's; "
          "argmin / elites / plan: requests with the same cheapest candidate, the same "
          f"{min(args.elites, s)} elites, a bit-identical CEM plan after {args.iterations} iterations; "
          "max|dplan|: largest plan difference (z-scored units)")

    graphs = int(torch._dynamo.utils.counters["stats"]["unique_graphs"])
    if variants.get("compiled"):
        print(f"compiled: {graphs} graph(s) built in this run (more than 1: it was compiled again for a new input)")
    shares = {c: share(base_prof, "categories_ms", c) for c in CATEGORIES}
    top = max((c for c in CATEGORIES if c != "matmul"), key=lambda c: shares[c])
    slide = next((p for p in base_prof["phases_ms"] if "re-run" in p), None)
    others = [k for k in agree if k != BASE]
    summary = (f"summary: {args.preset}, 1 request x {s} candidates, {torch.get_num_threads()} thread(s): float32 "
               f"eager {timing[BASE]['cand_per_s_cpu']:.0f} cand/s ({_pct(timing[BASE]['matmul_share_cpu']).strip()} "
               f"of the f32 matmul rate); matmul {_pct(shares['matmul']).strip()}, largest non-matmul {top} "
               f"{_pct(shares[top]).strip()}"
               + (f", window re-run steps {_pct(share(base_prof, 'phases_ms', slide)).strip()}" if slide else "")
               + "; vs eager: " + ", ".join([f"{k} {timing[k]['x_eager']:.2f}x" for k in others]
                                            + [f"{k} failed" for k in extra["failed"]])
               + "; plans identical: " + ", ".join(f"{k} {agree[k]['plan_identical']}/{agree[k]['requests']}"
                                                   for k in others)
               + "; lowest Spearman: " + ", ".join(f"{k} {min(agree[k]['spearman']):.4f}" for k in others))
    print("\n" + summary)
    if args.json:
        Path(args.json).write_text(json.dumps({
            "preset": args.preset, "samples": s, "horizon": h, "threads": torch.get_num_threads(),
            "torch": torch.__version__, "cpu_capability": torch.backends.cpu.get_cpu_capability(),
            "onednn_bf16": native_bf16, "flops_per_candidate": fpc, "categories": list(CATEGORIES),
            "profiles": profiles, "timing": timing, "agreement": agree,
            "matmul_ref": {"n": mm_n, "gflops_cpu": ref_cpu / 1e9, "gflops_wall": ref_wall / 1e9, "bf16_n": bf16_n,
                           "bf16_gflops_cpu": bf16_mm[1] / 1e9 if bf16_mm else None},
            "compile": {"backend": args.compile_backend, "seconds": extra["compile_s"], "setup_s": compile_total,
                        "graphs": graphs,
                        "failed": {k: reason for k, (_, reason) in extra["failed"].items()}},
            "variants": {k: desc for k, (_, _, desc) in variants.items()}, "summary": summary,
        }, indent=1))
    figures = page_figures(profiles, timing, agree, extra, ref_cpu, bf16_mm)
    figures["run_minutes"] = (time.perf_counter() - start) / 60
    write_results("bench_rollout_profile", figures, path=args.results)
    return 0


if __name__ == "__main__":
    sys.exit(main(ARGS))
