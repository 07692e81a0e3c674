"""Steps/s and renders/s of the MuJoCo tasks (Reacher, Cube) at 64 and 224 px.

Renders are timed with the speed settings (``fast_render=True``: no shadows, reflections, skybox,
haze or multisampling) and with MuJoCo's defaults (``fast_render=False``) in the same run, and the
ratio is printed. Each frame is of a new state (a step between frames, not timed as rendering), as
in collection. The last lines turn the figures into collection and evaluation times.

    MUJOCO_GL=egl .venv/bin/python bench/bench_mujoco_envs.py [--frames 20] [--steps 300]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from dalewm.envs import make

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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20, help="frames timed per task, resolution and setting")
    parser.add_argument("--steps", type=int, default=300, help="steps timed per task")
    args = parser.parse_args()

    print(f"{'task':8s} {'res':>4s} {'steps/s':>9s} {'renders/s fast':>15s} {'renders/s default':>18s} {'ratio':>6s}")
    figures: dict[tuple[str, int], tuple[float, float]] = {}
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
            print(f"{name:8s} {res:4d} {step_rate:9.0f} {rates[True]:15.1f} {rates[False]:18.1f} "
                  f"{rates[True] / rates[False]:5.1f}x")

    print("\nImplied times on one core with the speed settings (step + render per recorded frame):")
    for (name, res), (step_rate, render_rate) in figures.items():
        per_frame = 1.0 / step_rate + 1.0 / render_rate
        collect_h = 100_000 * per_frame / 3600
        eval_min = 50 * 50 * per_frame / 60
        print(f"  {name:8s} {res:4d} px: 100k-frame dataset {collect_h:5.2f} h; "
              f"one evaluation seed (50 episodes x 50 steps, frames only, no planning) {eval_min:5.2f} min")


if __name__ == "__main__":
    main()
