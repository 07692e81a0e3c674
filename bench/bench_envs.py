"""Benchmark of the 2-D tasks on one core: PushT and TwoRoom physics, step + render, the PushT expert.

Each figure is printed next to an in-process baseline and their ratio:

* PushT physics: gym-pusht's way of stepping (one persistent pymunk space, public API, Vec2d PD loop),
  against ``PushT.step`` (fresh space per contact step through pymunk's cffi binding, pymunk skipped
  when no contact is possible). Measured on a contact-heavy trajectory (the agent keeps pushing the
  block) and on uniform random actions.
* Rendering: drawing the same scene at 512 px and downscaling (box filter), which is what "draw at
  512 and resize" costs, against drawing directly at the target resolution.
* TwoRoom: ``step_batch`` on one row (numpy) against ``step`` (Python floats), and ``step_batch`` on
  300 rows (the oracle planner's batch) in states per second.

The PushT expert is timed over ``--expert-episodes`` episodes (default 100, as
``python -m dalewm.data.experts.pusht`` measures its success), each until its ``done`` or the task's
episode limit, as collection runs it: the cost estimate reads its steps and CPU seconds per episode.

Run: ``python bench/bench_envs.py`` (about five minutes, four of them the expert's episodes); it writes
``bench/results/bench_envs.json``. Threads are pinned to 1 before numpy loads; rates are per CPU second
of this process (``time.process_time``), so other load on a shared machine does not distort them much.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
import pymunk
from PIL import Image

from dalewm.envs import pusht as P
from dalewm.envs import render as rz
from dalewm.envs.pusht import PushT
from dalewm.envs.tworoom import TwoRoom

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results_file import add_results_argument, write_results  # noqa: E402

try:  # SPEC: torch threads 1 as well, where torch is present
    import torch

    torch.set_num_threads(1)
except ImportError:
    pass


def rate(fn, n: int) -> float:
    """Calls per CPU second of ``fn(i)`` for i in range(n), best of three runs.

    CPU time of this (single-threaded) process, not wall time, so that other load on a shared
    machine does not count; the baseline and ours are measured alike.
    """
    best = math.inf
    for _ in range(3):
        t = time.process_time()
        for i in range(n):
            fn(i)
        best = min(best, time.process_time() - t)
    return n / best


class GymStylePushT:
    """gym-pusht's stepping: one persistent pymunk space, public API, PD loop on Vec2d (baseline)."""

    def __init__(self):
        space = self.space = pymunk.Space()
        space.damping = 0.0
        for a, b in P.WALL_LINES:
            space.add(pymunk.Segment(space.static_body, a, b, P.WALL_LINE_RADIUS))
        self.agent = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        space.add(self.agent, pymunk.Circle(self.agent, P.AGENT_RADIUS))
        self.block = pymunk.Body(P.BLOCK_MASS, P.BLOCK_MOMENT)
        space.add(self.block, pymunk.Poly(self.block, P.BAR), pymunk.Poly(self.block, P.STEM))

    def set_state(self, s) -> None:
        self.agent.position = (float(s[0]), float(s[1]))
        self.agent.velocity = (float(s[5]), float(s[6]))
        self.block.angle = float(s[4])
        self.block.position = (float(s[2]), float(s[3]))

    def get_state(self) -> np.ndarray:
        return np.array([*self.agent.position, *self.block.position, self.block.angle, *self.agent.velocity])

    def step(self, a) -> np.ndarray:
        target = self.agent.position + pymunk.Vec2d(float(a[0]), float(a[1])) * P.ACTION_SCALE
        for _ in range(P.SUBSTEPS):
            acc = P.KP * (target - self.agent.position) + P.KV * (pymunk.Vec2d(0, 0) - self.agent.velocity)
            self.agent.velocity += acc * P.DT
            self.space.step(P.DT)
        return self.get_state()


def render_supersampled(state: np.ndarray, resolution: int) -> np.ndarray:
    """The PushT frame drawn at 512 px and box-filtered down to ``resolution`` (baseline)."""
    env = _BIG
    return np.asarray(Image.fromarray(env.render_state(state)).resize((resolution, resolution), Image.BOX))


_BIG = PushT(resolution=512)


def pusht_actions(kind: str, n: int, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    """Episodes [(start state, actions)] of about ``n`` steps in all: 'expert' replays the PushT
    expert's pushing (what data collection runs), 'random' is uniform in the action box."""
    from dalewm.data.experts.pusht import PushTExpert

    env = PushT(resolution=32)
    rng = np.random.default_rng(seed)
    expert = PushTExpert(seed=seed)
    out, total, ep = [], 0, 0
    while total < n:
        s0 = s = env.reset(seed + ep)
        expert.reset(env, seed + ep)
        acts = []
        for _ in range(min(300, n - total)):
            a = expert.act(env, s) if kind == "expert" else rng.uniform(-1.0, 1.0, 2)
            s = env.step(a)
            acts.append(a)
            if kind == "expert" and expert.done(env, s):
                break
        out.append((s0, np.stack(acts)))
        total += len(acts)
        ep += 1
    return out


def _flatten(episodes) -> tuple[list[np.ndarray | None], np.ndarray]:
    """Per step: the state to set first (None: continue) and the action."""
    starts, acts = [], []
    for s0, a in episodes:
        starts += [s0] + [None] * (len(a) - 1)
        acts.append(a)
    return starts, np.concatenate(acts)


def bench_pusht(n: int) -> dict:
    print("PushT (per CPU second; baseline = gym-pusht-style persistent pymunk space)")
    figures = {}
    expert_eps = pusht_actions("expert", n)
    for kind, episodes in (("expert", expert_eps), ("random", pusht_actions("random", n))):
        starts, acts = _flatten(episodes)
        ours, base = PushT(resolution=64), GymStylePushT()

        def run(i, env):
            if starts[i] is not None:
                env.set_state(starts[i])
            env.step(acts[i])

        r_ours = rate(lambda i: run(i, ours), len(acts))
        r_base = rate(lambda i: run(i, base), len(acts))
        moved = _contact_fraction(episodes)
        figures[f"pusht_physics_steps_per_s_{kind}"] = r_ours
        figures[f"pusht_physics_steps_per_s_{kind}_baseline"] = r_base
        if kind == "expert":
            figures["pusht_expert_contact_fraction"] = moved
        print(f"  physics steps/s, {kind} actions ({moved:4.0%} of steps move the block): "
              f"{r_ours:8.0f}  baseline {r_base:6.0f}  ratio {r_ours / r_base:5.1f}x")
    starts, acts = _flatten(expert_eps)
    traj = []
    sim = PushT(resolution=32)
    for i, a in enumerate(acts):
        if starts[i] is not None:
            sim.set_state(starts[i])
        traj.append(sim.step(a))
    k = min(len(acts), max(n // 4, 100))
    for res in (64, 224):
        env, base = PushT(resolution=res), GymStylePushT()

        def run_ours(i, env=env):
            if starts[i] is not None:
                env.set_state(starts[i])
            env.step(acts[i])
            env.render()

        def run_base(i, env=base, res=res):
            if starts[i] is not None:
                env.set_state(starts[i])
            render_supersampled(env.step(acts[i]), res)

        r_ours, r_base = rate(run_ours, k), rate(run_base, k)
        figures[f"pusht_step_render_per_s_{res}"] = r_ours
        figures[f"pusht_step_render_per_s_{res}_baseline"] = r_base
        print(f"  step+render/s {res:3d} px: {r_ours:8.0f}  baseline (gym-style step, 512 px + downscale) "
              f"{r_base:5.0f}  ratio {r_ours / r_base:5.1f}x")
        r_render = rate(lambda i, env=env: env.render_state(traj[i]), k)
        r_super = rate(lambda i, res=res: render_supersampled(traj[i], res), k)
        print(f"  render/s      {res:3d} px: {r_render:8.0f}  baseline (512 px + downscale) {r_super:5.0f}  "
              f"ratio {r_render / r_super:5.1f}x")
    return figures


def _contact_fraction(episodes) -> float:
    env = PushT(resolution=32)
    moved = total = 0
    for s0, acts in episodes:
        env.set_state(s0)
        prev = s0
        for a in acts:
            s = env.step(a)
            moved += not np.array_equal(s[2:5], prev[2:5])
            prev = s
        total += len(acts)
    return moved / total


def bench_tworoom(n: int) -> dict:
    print("TwoRoom (per CPU second; baseline = numpy step_batch on one row)")
    env = TwoRoom(resolution=64)
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1.0, 1.0, size=(n, 2))
    env.reset(0)
    r_step = rate(lambda i: env.step(acts[i]), n)
    state = env.get_state()[None]

    def batch_one(i):
        nonlocal state
        state = env.step_batch(state, acts[i][None])

    r_one = rate(batch_one, n)
    figures = {"tworoom_steps_per_s": r_step, "tworoom_steps_per_s_baseline": r_one}
    print(f"  physics steps/s: {r_step:9.0f}  baseline {r_one:7.0f}  ratio {r_step / r_one:5.1f}x")
    states = np.stack([env.reset(s) for s in range(300)])
    batch_acts = rng.uniform(-1.0, 1.0, size=(50, 300, 2))
    cur = states

    def batch(i):
        nonlocal cur
        cur = env.step_batch(cur, batch_acts[i % 50])

    r_batch = rate(batch, 500)
    figures["tworoom_step_batch_states_per_s"] = r_batch * 300
    print(f"  step_batch, 300 rows: {r_batch * 300:9.0f} states/s ({r_batch * 300 / r_step:4.0f}x single steps)")
    for res in (64, 224):
        e = TwoRoom(resolution=res)
        e.reset(1)
        big = TwoRoom(resolution=896)  # 4 x 224: the supersampling baseline

        def run_ours(i, e=e):
            e.step(acts[i])
            e.render()

        def run_base(i, e=e):
            s = e.step(acts[i])
            Image.fromarray(big.render_state(s)).resize((res, res), Image.BOX)

        k = min(n, max(n // 4, 100))
        r_ours, r_base = rate(run_ours, k), rate(run_base, k)
        figures[f"tworoom_step_render_per_s_{res}"] = r_ours
        figures[f"tworoom_step_render_per_s_{res}_baseline"] = r_base
        print(f"  step+render/s {res:3d} px: {r_ours:9.0f}  baseline (896 px + downscale) {r_base:6.0f}  "
              f"ratio {r_ours / r_base:5.1f}x")
    return figures


def bench_expert(episodes: int) -> dict:
    from dalewm.data.experts import episode_limit
    from dalewm.data.experts.pusht import PushTExpert

    env = PushT(resolution=32)
    expert = PushTExpert(seed=0)
    steps, wins = 0, 0
    t = time.process_time()
    for ep in range(episodes):
        s = env.reset(ep)
        expert.reset(env, ep)
        for _ in range(episode_limit("pusht")):
            s = env.step(expert.act(env, s))
            steps += 1
            if expert.done(env, s):
                break
        wins += expert.succeeded(env, s)
    dt = time.process_time() - t
    print(f"PushT expert (noise {expert.noise}, until done): {1e3 * dt / steps:.1f} CPU ms per step, "
          f"{dt / episodes:.2f} s per episode of {steps / episodes:.0f} steps; {wins}/{episodes} at the goal pose")
    return {"pusht_expert_steps_per_episode": steps / episodes, "pusht_expert_s_per_episode": dt / episodes,
            "pusht_expert_successes": wins, "pusht_expert_episodes": episodes}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=2000, help="steps per physics measurement")
    parser.add_argument("--expert-episodes", type=int, default=100)
    add_results_argument(parser)
    a = parser.parse_args()
    rz.raster_for(512, P.WORLD_SIZE)
    figures = {**bench_pusht(a.steps), **bench_tworoom(a.steps), **bench_expert(a.expert_episodes)}
    write_results("bench_envs", figures, path=a.results)


if __name__ == "__main__":
    main()
