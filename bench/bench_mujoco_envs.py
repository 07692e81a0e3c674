"""Steps/s and renders/s of the MuJoCo tasks (Reacher, Cube) at 64 and 224 px.

Renders are timed with the speed settings (``fast_render=True``: no shadows, reflections, skybox,
haze or multisampling) and with MuJoCo's defaults (``fast_render=False``) in the same run, and the
ratio is printed. Each frame is of a new state (a step between frames, not timed as rendering), as
in collection. The last lines turn the figures into collection and evaluation times, and time the Cube
expert over ``--expert-episodes`` episodes (default 100, as ``python -m dalewm.data.experts.cube``
measures its success), each until its ``done`` as collection runs it: the cost estimate reads its steps
per episode.

    MUJOCO_GL=egl .venv/bin/python bench/bench_mujoco_envs.py [--frames 20] [--steps 300]

writes ``bench/results/bench_mujoco_envs.json``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from dalewm.envs import make

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results_file import add_results_argument, write_results  # noqa: E402

RESOLUTIONS = (64, 224)
TASKS = ("reacher", "cube")


def steps_per_second(task, steps: int) -> float:
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (steps, task.action_dim))
    task.reset(0)
    t0 = time.perf_counter()
    for a in actions:
        task.step(a)
    return steps / (time.perf_counter() - t0)


def renders_per_second(task, frames: int) -> float:
    rng = np.random.default_rng(1)
    task.reset(1)
    task.render()  # the GL context and the model's buffers are made on the first frame
    spent = 0.0
    for _ in range(frames):
        task.step(rng.uniform(-1, 1, task.action_dim))
        t0 = time.perf_counter()
        task.render()
        spent += time.perf_counter() - t0
    return frames / spent


def cube_expert(episodes: int) -> dict:
    """Steps per episode of the Cube expert, each episode until its ``done`` or the task's limit."""
    from dalewm.data.experts import episode_limit
    from dalewm.data.experts.cube import CubeExpert

    task = make("cube", resolution=32)  # no frame is rendered
    expert = CubeExpert(seed=0)
    steps = wins = 0
    t0 = time.perf_counter()
    try:
        for ep in range(episodes):
            state = task.reset(ep)
            expert.reset(task, ep)
            for _ in range(episode_limit("cube")):
                state = task.step(expert.act(task, state))
                steps += 1
                if expert.done(task, state):
                    break
            wins += expert.succeeded(task, state)
    finally:
        task.close()
    dt = time.perf_counter() - t0
    print(f"\nCube expert (noise {expert.noise}, until done): {dt / episodes:.2f} s per episode of "
          f"{steps / episodes:.0f} steps; {wins}/{episodes} at the goal")
    return {"cube_expert_steps_per_episode": steps / episodes, "cube_expert_successes": wins,
            "cube_expert_episodes": episodes}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20, help="frames timed per task, resolution and setting")
    parser.add_argument("--steps", type=int, default=300, help="steps timed per task")
    parser.add_argument("--expert-episodes", type=int, default=100, help="Cube expert episodes timed")
    add_results_argument(parser)
    args = parser.parse_args()

    print(f"{'task':8s} {'res':>4s} {'steps/s':>9s} {'renders/s fast':>15s} {'renders/s default':>18s} {'ratio':>6s}")
    figures: dict[tuple[str, int], tuple[float, float]] = {}
    results: dict[str, float] = {}
    for name in TASKS:
        step_rate = None
        for res in RESOLUTIONS:
            rates = {}
            for fast in (True, False):
                task = make(name, resolution=res, fast_render=fast)
                try:
                    if step_rate is None:
                        step_rate = steps_per_second(task, args.steps)
                    frames = args.frames if fast else max(5, args.frames // 4)
                    rates[fast] = renders_per_second(task, frames)
                finally:
                    task.close()
            figures[name, res] = (step_rate, rates[True])
            results[f"{name}_steps_per_s"] = step_rate
            results[f"{name}_render_per_s_{res}"] = rates[True]
            results[f"{name}_render_per_s_{res}_baseline"] = rates[False]
            results[f"{name}_render_ratio_{res}"] = rates[True] / rates[False]
            print(f"{name:8s} {res:4d} {step_rate:9.0f} {rates[True]:15.1f} {rates[False]:18.1f} "
                  f"{rates[True] / rates[False]:5.1f}x")

    print("\nImplied times on one core with the speed settings (step + render per recorded frame):")
    for (name, res), (step_rate, render_rate) in figures.items():
        per_frame = 1.0 / step_rate + 1.0 / render_rate
        collect_h = 100_000 * per_frame / 3600
        eval_min = 50 * 50 * per_frame / 60
        print(f"  {name:8s} {res:4d} px: 100k-frame dataset {collect_h:5.2f} h; "
              f"one evaluation seed (50 episodes x 50 steps, frames only, no planning) {eval_min:5.2f} min")
    results.update(cube_expert(args.expert_episodes))
    write_results("bench_mujoco_envs", results, path=args.results)


if __name__ == "__main__":
    main()
