"""Scripted PushT expert: plans pushes in an exact private copy of the simulator.

Why: world models trained on PushT data are only as good as the demonstrations (SPEC section 4); a
random-push policy gives planners with a fraction of an expert's success. This expert pushes the T to
the goal pose (256, 256, pi/4) on purpose, translating and rotating it the way a person does: walk
around the block to a chosen contact point, then push it along the contact normal.

How: the pusher is round and frictionless and the block moves only while pushed (damping 0), so the
effect of a push is set by its contact point. At every decision the expert simulates a fixed set of
push primitives from the current state in a private ``PushT`` (``set_state`` is exact, so a
simulated outcome is exactly what executing the same actions produces):

1. approach: a collision-free path in the block frame from the agent to a stand-off point in front of
   one of ~40 contact points on the T's outline (around the block along its convex hull, grown by the
   agent radius plus a margin), tracked by a one-step inverse of the PD controller;
2. push: up to ``PUSH_STEPS`` steps of ``PUSH_LENGTH`` units along the inward normal.

Every prefix of every push is scored by the block-pose error ``|dp| + ANGLE_WEIGHT * |dtheta|`` plus a
small cost per step; the expert executes the best primitive prefix and decides again. When no
primitive improves the pose (a local minimum), it looks one primitive further ahead from the most
promising end states. Optional Gaussian action noise diversifies the data; decisions are re-made
after every primitive, so the noise is corrected.

``python -m dalewm.data.experts.pusht`` measures the success rate from random starts.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Sequence

import numpy as np

from dalewm.envs.pusht import AGENT_RADIUS, BAR_BOX, GOAL_POSE, STEM_BOX, PushT, agent_path

EPISODE_LIMIT = 600           # raw steps (60 s at 10 Hz): room for the slow expert's longer episodes
ANGLE_WEIGHT = 60.0           # world units of position error worth one radian of angle error
STEP_COST = 0.5               # cost per raw step spent, so that short primitives win ties
PUSH_LENGTH = 12.0            # agent displacement per push step
PUSH_STEPS = 8
APPROACH_LENGTH = 40.0        # agent displacement per approach step (about its top speed)
APPROACH_STEPS = 25
STANDOFF = 5.0                # gap between the agent disc and the T at the start of a push
CLEARANCE = AGENT_RADIUS + 3.0  # the approach keeps the agent centre this far from the T
HULL_MARGIN = AGENT_RADIUS + 7.0
LOOKAHEAD_BRANCHES = 4
DONE_ERROR = 10.0             # pose error at which an episode counts as finished (well inside success)
DEFAULT_NOISE = 0.1           # action-noise std used for data collection
DEFAULT_PACE = 0.35           # speed of pushes and approaches, as a fraction of the lengths above
# Pace 0.35: at full pace the expert turned the T by a median 0.76 rad in the 24 steps between an
# evaluation start and its goal, and the oracle planner (pose cost, the paper's CEM and 50-step budget)
# solved 19 of 60 of those episodes; at half pace 48 of 60; at pace 0.35 the goals lie about a third as
# far and the oracle reaches the 90% an evaluation's ceiling must (docs/science.md, Data: goal difficulty).

# The T's outline (CoG frame) as edges (start, end, outward normal); see dalewm.envs.pusht.
_T_OUTLINE = (
    ((-60.0, -45.0), (60.0, -45.0), (0.0, -1.0)),   # top of the bar
    ((60.0, -45.0), (60.0, -15.0), (1.0, 0.0)),     # right end of the bar
    ((60.0, -15.0), (15.0, -15.0), (0.0, 1.0)),     # right underside of the bar
    ((15.0, -15.0), (15.0, 75.0), (1.0, 0.0)),      # right side of the stem
    ((15.0, 75.0), (-15.0, 75.0), (0.0, 1.0)),      # bottom of the stem
    ((-15.0, 75.0), (-15.0, -15.0), (-1.0, 0.0)),   # left side of the stem
    ((-15.0, -15.0), (-60.0, -15.0), (0.0, 1.0)),   # left underside of the bar
    ((-60.0, -15.0), (-60.0, -45.0), (-1.0, 0.0)),  # left end of the bar
)
_HULL = ((-60.0, -45.0), (60.0, -45.0), (60.0, -15.0), (15.0, 75.0), (-15.0, 75.0), (-60.0, -15.0))


def _dist_to_t(x: float, y: float) -> float:
    """Distance from a block-frame point to the T (0 inside)."""
    best = math.inf
    for cx, cy, hx, hy in (BAR_BOX, STEM_BOX):
        qx = max(abs(x - cx) - hx, 0.0)
        qy = max(abs(y - cy) - hy, 0.0)
        best = min(best, math.hypot(qx, qy))
    return best


def _segment_clear(p: tuple[float, float], q: tuple[float, float], clearance: float = CLEARANCE) -> bool:
    """Whether a block-frame segment keeps ``clearance`` from the T (sampled every 2 units)."""
    n = max(int(math.hypot(q[0] - p[0], q[1] - p[1]) / 2.0), 1)
    for i in range(n + 1):
        t = i / n
        if _dist_to_t(p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])) < clearance:
            return False
    return True


def _hull_nodes() -> list[tuple[float, float]]:
    """Way points around the T: its convex hull grown by HULL_MARGIN (mitred), with 2 points per edge."""
    h = np.array(_HULL)
    k = len(h)
    normals = []
    for i in range(k):
        e = h[(i + 1) % k] - h[i]
        n = np.array([e[1], -e[0]]) / np.linalg.norm(e)
        if np.dot(n, h[i] - h.mean(axis=0)) < 0:
            n = -n
        normals.append(n)
    verts = []
    for i in range(k):
        n1, n2 = normals[i - 1], normals[i]
        verts.append(h[i] + HULL_MARGIN * (n1 + n2) / (1.0 + float(np.dot(n1, n2))))
    nodes = []
    for i in range(k):
        a, b = verts[i], verts[(i + 1) % k]
        nodes += [tuple(a), tuple(a + (b - a) / 3.0), tuple(a + 2.0 * (b - a) / 3.0)]
    return nodes


def _contact_candidates() -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """(stand-off point, inward push direction) pairs along the T's outline, block frame."""
    out = []
    for (x0, y0), (x1, y1), (nx, ny) in _T_OUTLINE:
        length = math.hypot(x1 - x0, y1 - y0)
        k = max(int(round(length / 13.0)), 2)
        for i in range(k):
            t = (i + 0.5) / k
            cx, cy = x0 + t * (x1 - x0), y0 + t * (y1 - y0)
            sx, sy = cx + nx * (AGENT_RADIUS + STANDOFF), cy + ny * (AGENT_RADIUS + STANDOFF)
            if _dist_to_t(sx, sy) >= CLEARANCE:
                out.append(((sx, sy), (-nx, -ny)))
    return out


def _hull_arcs(nodes: list[tuple[float, float]]) -> tuple[np.ndarray, np.ndarray]:
    """Cumulative length along the node cycle, and the shorter way round between any two nodes."""
    k = len(nodes)
    cum = np.concatenate([[0.0], np.cumsum([math.dist(nodes[i], nodes[(i + 1) % k]) for i in range(k)])])
    d = np.abs(cum[:k, None] - cum[None, :k])
    return cum, np.minimum(d, cum[-1] - d)


_NODES = _hull_nodes()
_CANDIDATES = _contact_candidates()
_CUM, _ARC = _hull_arcs(_NODES)  # the grown hull is convex and clear of the T: its arcs are safe ways
_CAND_VIS = [[j for j, n in enumerate(_NODES) if _segment_clear(s, n)] for s, _ in _CANDIDATES]

# One-step model of the PD-driven agent (linear, per axis): after one control step with relative
# target u, p1 - p0 = A u + B v0 (see dalewm.envs.pusht.agent_path).
_A = agent_path(0.0, 0.0, 0.0, 0.0, 1.0, 0.0)[-1][0]
_B = agent_path(0.0, 0.0, 1.0, 0.0, 0.0, 0.0)[-1][0]


def _action_to(state: np.ndarray, dx: float, dy: float) -> np.ndarray:
    """The raw action that moves the agent by (dx, dy) in one step, scaled into the action box."""
    ux = (dx - _B * state[5]) / _A / 100.0
    uy = (dy - _B * state[6]) / _A / 100.0
    m = max(abs(ux), abs(uy))
    if m > 1.0:
        ux, uy = ux / m, uy / m
    return np.array([ux, uy])


def _to_block(state: np.ndarray, x: float, y: float) -> tuple[float, float]:
    c, s = math.cos(state[4]), math.sin(state[4])
    dx, dy = x - state[2], y - state[3]
    return c * dx + s * dy, -s * dx + c * dy


def _to_world(state: np.ndarray, x: float, y: float) -> tuple[float, float]:
    c, s = math.cos(state[4]), math.sin(state[4])
    return state[2] + c * x - s * y, state[3] + s * x + c * y


_IDLE = (np.zeros(2),)  # the plan "stand still for one step"


def pose_error(state: np.ndarray, goal_pose: tuple = GOAL_POSE) -> float:
    """|block position error| + ANGLE_WEIGHT * |wrapped angle error|."""
    da = (state[4] - goal_pose[2] + math.pi) % (2.0 * math.pi) - math.pi
    return math.hypot(state[2] - goal_pose[0], state[3] - goal_pose[1]) + ANGLE_WEIGHT * abs(da)


class PushTExpert:
    """Policy protocol: ``reset(task, episode_seed)``, ``act(task, state) -> raw action`` (2-D)."""

    def __init__(self, seed: int = 0, noise: float = DEFAULT_NOISE, goal_pose: tuple = GOAL_POSE,
                 pace: float = DEFAULT_PACE):
        if not 0.0 < pace <= 1.0:
            raise ValueError(f"pusht expert: pace must be in (0, 1], got {pace}")
        self.seed = int(seed)
        self.noise = float(noise)
        self.pace = float(pace)
        # A slower pace moves the agent less per step and takes proportionally more steps for the same
        # push or approach, at the same cost per unit of agent motion.
        self.push_length = PUSH_LENGTH * self.pace
        self.push_steps = math.ceil(PUSH_STEPS / self.pace)
        self.approach_length = APPROACH_LENGTH * self.pace
        self.approach_steps = math.ceil(APPROACH_STEPS / self.pace)
        self.step_cost = STEP_COST * self.pace
        self.goal_pose = tuple(float(v) for v in goal_pose)
        self._sim = PushT(resolution=32)
        self._queue: list[np.ndarray] = []
        self._idle = False
        self._rng = np.random.default_rng(self.seed)

    def reset(self, task, episode_seed: int) -> None:
        """Start an episode; the noise stream depends on (seed, episode_seed) only."""
        friction = float(getattr(task, "contact_friction", 0.0))
        if friction != self._sim.contact_friction:  # plan with the task's own physics
            self._sim = PushT(resolution=32, contact_friction=friction)
        self._rng = np.random.default_rng(np.random.SeedSequence([self.seed, int(episode_seed)]))
        self._queue = []
        self._idle = False

    def act(self, task, state: np.ndarray) -> np.ndarray:
        state = np.asarray(state, dtype=np.float64)
        if not self._queue:
            self._queue = self._plan(state)
            self._idle = self._queue is _IDLE
            self._queue = list(self._queue)
        action = self._queue.pop(0)
        if self.noise > 0:
            action = action + self._rng.normal(0.0, self.noise, size=2)
        return np.clip(action, -1.0, 1.0)

    def succeeded(self, task, state: np.ndarray) -> bool:
        """The block at the goal pose (position error < 20, wrapped angle error < pi/9)."""
        return self._sim.block_at_goal(state, self.goal_pose)

    def done(self, task, state: np.ndarray) -> bool:
        """At the goal pose, and either close to it (DONE_ERROR) or with no push left that helps."""
        return self.succeeded(task, state) and (self._idle or pose_error(state, self.goal_pose) < DONE_ERROR)

    # -- planning ----------------------------------------------------------------------------
    def _plan(self, state: np.ndarray) -> Sequence[np.ndarray]:
        """The best primitive prefix from ``state``, with a one-primitive lookahead when stuck."""
        base = pose_error(state, self.goal_pose)
        results = self._primitives(state)
        if not results:
            return _IDLE
        results.sort(key=lambda r: r[0])
        best = results[0]
        if best[0] < base - 1.0:
            return best[1]
        # Stuck: the best two-primitive sequence among the most promising first primitives.
        chosen, chosen_score = best, best[0]
        for score, actions, end in results[:LOOKAHEAD_BRANCHES]:
            nxt = self._primitives(end)
            if nxt:
                s2 = min(r[0] for r in nxt) + self.step_cost * len(actions)
                if s2 < chosen_score:
                    chosen, chosen_score = (score, actions, end), s2
        if chosen_score >= base - 1.0:
            return _IDLE  # nothing helps (at the goal, say): stand still
        return chosen[1]

    def _approach_path(self, state: np.ndarray, k: int) -> list[tuple[float, float]] | None:
        """Block-frame way points from the agent to stand-off point ``k`` (None: no path found)."""
        q = _to_block(state, state[0], state[1])
        target = _CANDIDATES[k][0]
        start: list[tuple[float, float]] = []
        d = _dist_to_t(*q)
        if d < CLEARANCE:  # touching the T after a push: back off along the way out first
            best = max(((math.cos(t), math.sin(t)) for t in np.linspace(0, 2 * math.pi, 16, endpoint=False)),
                       key=lambda u: _dist_to_t(q[0] + 8.0 * u[0], q[1] + 8.0 * u[1]))
            q = (q[0] + (CLEARANCE - d + 3.0) * best[0], q[1] + (CLEARANCE - d + 3.0) * best[1])
            start = [q]
        if _segment_clear(q, target):
            return start + [target]
        vis_q = [i for i, n in enumerate(_NODES) if _segment_clear(q, n)]
        vis_t = _CAND_VIS[k]
        if not vis_q or not vis_t:
            return None
        best_len, best_ij = math.inf, None
        for i in vis_q:
            di = math.dist(q, _NODES[i])
            for j in vis_t:
                length = di + _ARC[i, j] + math.dist(_NODES[j], target)
                if length < best_len:
                    best_len, best_ij = length, (i, j)
        i, j = best_ij
        n = len(_NODES)
        forward = (_CUM[j] - _CUM[i]) % _CUM[-1]
        step = 1 if forward <= _CUM[-1] - forward else -1
        nodes = [i]
        while nodes[-1] != j:
            nodes.append((nodes[-1] + step) % n)
        return start + [_NODES[m] for m in nodes] + [target]

    def _follow(self, sim: PushT, s: np.ndarray, points: list[tuple[float, float]]) -> list[np.ndarray] | None:
        """Drive the agent along a world polyline at ``approach_length`` per step (None: end not reached).

        Each step aims at the point one step length further along the path than the last aim, less
        the distance the agent lags behind it, so the motion is smooth through way points.
        """
        pts = np.asarray(points, dtype=np.float64)
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        total = float(cum[-1])
        actions: list[np.ndarray] = []
        aim = 0.0
        lag = 0.0
        while len(actions) < self.approach_steps:
            if aim >= total and lag < 1.0:
                return actions
            aim = min(total, aim + max(self.approach_length - lag, 0.0))
            i = min(int(np.searchsorted(cum, aim, side="right")) - 1, len(seg) - 1)
            t = (aim - cum[i]) / seg[i] if seg[i] > 0 else 0.0
            gx, gy = pts[i] + t * (pts[i + 1] - pts[i])
            a = _action_to(s, gx - s[0], gy - s[1])
            s = sim.step(a)
            actions.append(a)
            lag = math.hypot(gx - s[0], gy - s[1])
        return None

    def _primitives(self, state: np.ndarray) -> list[tuple[float, list[np.ndarray], np.ndarray]]:
        """(score, actions, end state) of the best prefix of every push primitive from ``state``."""
        sim = self._sim
        out = []
        for k in range(len(_CANDIDATES)):
            path = self._approach_path(state, k)
            if path is None:
                continue
            sim.set_state(state)  # way points are in the frame of the block at decision time
            actions = self._follow(sim, state, [(state[0], state[1])] + [_to_world(state, *p) for p in path])
            if actions is None:
                continue
            s = sim.get_state()
            ux, uy = _CANDIDATES[k][1]
            c, sn = math.cos(state[4]), math.sin(state[4])
            wx, wy = c * ux - sn * uy, sn * ux + c * uy
            best = None
            for i in range(self.push_steps):
                a = _action_to(s, wx * self.push_length, wy * self.push_length)
                s = sim.step(a)
                actions.append(a)
                score = pose_error(s, self.goal_pose) + self.step_cost * len(actions)
                if best is None or score < best[0]:
                    best = (score, list(actions), s.copy())
            out.append(best)
        return out


def success_rate(episodes: int = 100, seed: int = 0, limit: int = EPISODE_LIMIT, noise: float = DEFAULT_NOISE,
                 verbose: bool = False, pace: float = DEFAULT_PACE) -> tuple[float, float, float]:
    """(success rate, mean steps to success, seconds per episode) over reset seeds 0..episodes-1.

    An episode succeeds when the block reaches the goal pose (``PushT.block_at_goal``) within
    ``limit`` raw steps.
    """
    task = PushT(resolution=32)
    expert = PushTExpert(seed=seed, noise=noise, pace=pace)
    wins, steps_to_win = 0, []
    t0 = time.perf_counter()
    for episode in range(episodes):
        state = task.reset(episode)
        expert.reset(task, episode)
        for t in range(limit):
            state = task.step(expert.act(task, state))
            if expert.succeeded(task, state):
                wins += 1
                steps_to_win.append(t + 1)
                break
        if verbose:
            print(f"episode {episode}: {'success' if expert.succeeded(task, state) else 'failure'} "
                  f"error {pose_error(state):.1f}", flush=True)
    seconds = (time.perf_counter() - t0) / episodes
    return wins / episodes, float(np.mean(steps_to_win)) if steps_to_win else math.nan, seconds


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description="Success rate of the scripted PushT expert")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--limit", type=int, default=EPISODE_LIMIT, help="raw steps per episode at most")
    parser.add_argument("--noise", type=float, default=DEFAULT_NOISE, help="std of the Gaussian action noise")
    parser.add_argument("--pace", type=float, default=DEFAULT_PACE, help="push and approach speed, fraction of full")
    parser.add_argument("--verbose", action="store_true")
    a = parser.parse_args()
    rate, mean_steps, sec = success_rate(a.episodes, a.seed, a.limit, a.noise, a.verbose, a.pace)
    print(f"pusht expert: {rate:.1%} success over {a.episodes} episodes (limit {a.limit} steps, noise {a.noise}, "
          f"pace {a.pace}); "
          f"{mean_steps:.0f} steps to success on average; {sec:.2f} s per episode")
