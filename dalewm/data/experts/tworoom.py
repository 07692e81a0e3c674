"""Noisy TwoRoom expert: walks to random goal points, through the door when the goal is across.

Why: TwoRoom data must show the one non-trivial fact of the task, that the rooms connect only
through the door, with enough action noise to cover the action space around purposeful motion
(SPEC section 4: TwoRoom is collected by a noisy expert).

Each goal is a free point drawn uniformly in the other room with probability ``other_room`` (else in
the agent's own room). The expert heads for the door's approach point on its own side, passes the
door along its centre line to the approach point on the other side, then heads for the goal; a goal
reached (within ``reach``) is replaced by a new one, so a whole episode is purposeful motion. The
rule depends on the current position only, so action noise never derails it. Gaussian noise (std
``noise``) is added to every action; actions are clipped to [-1, 1]^2.
"""

from __future__ import annotations

import argparse

import numpy as np

from dalewm.envs.tworoom import (AGENT_RADIUS, DOOR_HALF_WIDTH, DOOR_Y, STEP_SIZE, SUCCESS_DISTANCE,
                                 WALL_HALF_THICKNESS, WALL_X, TwoRoom, sample_free)

EPISODE_LIMIT = 100  # raw steps; a room-to-room walk takes 30-50
_APPROACH = WALL_HALF_THICKNESS + AGENT_RADIUS + 12.0  # approach points this far from the wall's axis
_PASSAGE = WALL_HALF_THICKNESS + AGENT_RADIUS            # |x - 112| below this: disc within the wall's span
_LANE = DOOR_HALF_WIDTH - AGENT_RADIUS                     # |y - 112| below this: lined up with the door


class TwoRoomExpert:
    """Policy protocol: ``reset(task, episode_seed)``, ``act(task, state) -> raw action`` (2-D)."""

    def __init__(self, seed: int = 0, noise: float = 0.3, other_room: float = 0.8,
                 reach: float = SUCCESS_DISTANCE / 2):
        self.seed = int(seed)
        self.noise = float(noise)
        self.other_room = float(other_room)
        self.reach = float(reach)
        self.goal = np.array([WALL_X, DOOR_Y])
        self.goals_reached = 0
        self._rng = np.random.default_rng(self.seed)

    def reset(self, task, episode_seed: int) -> None:
        """Start an episode from the task's current state (already reset for this episode)."""
        self._rng = np.random.default_rng(np.random.SeedSequence([self.seed, int(episode_seed)]))
        self.goals_reached = 0
        self.goal = self._new_goal(task.get_state())

    def _new_goal(self, xy: np.ndarray) -> np.ndarray:
        side = -1 if xy[0] < WALL_X else 1
        room = -side if self._rng.random() < self.other_room else side
        return sample_free(self._rng, 1, room)[0]

    def waypoint(self, xy: np.ndarray) -> np.ndarray:
        """Where to head from ``xy`` for the current goal."""
        side = -1 if xy[0] < WALL_X else 1
        goal_side = -1 if self.goal[0] < WALL_X else 1
        off = xy[0] - WALL_X
        if off * goal_side > _PASSAGE:  # clear of the wall on the goal's side
            return self.goal
        in_door = abs(off) <= _PASSAGE
        lined_up = abs(off) <= _APPROACH + 1.0 and abs(xy[1] - DOOR_Y) < _LANE
        if in_door or lined_up:
            return np.array([WALL_X + goal_side * _APPROACH, DOOR_Y])
        return np.array([WALL_X + side * _APPROACH, DOOR_Y])

    def act(self, task, state: np.ndarray) -> np.ndarray:
        xy = np.asarray(state, dtype=np.float64)
        if np.linalg.norm(xy - self.goal) < self.reach:
            self.goals_reached += 1
            self.goal = self._new_goal(xy)
        d = (self.waypoint(xy) - xy) / STEP_SIZE
        d = d / max(1.0, float(np.max(np.abs(d))))
        if self.noise > 0:
            d = d + self._rng.normal(0.0, self.noise, size=2)
        return np.clip(d, -1.0, 1.0)

    def succeeded(self, task, state: np.ndarray) -> bool:
        """Whether at least one goal was reached (or the current one is within the success distance)."""
        return self.goals_reached > 0 or bool(np.linalg.norm(np.asarray(state) - self.goal) < SUCCESS_DISTANCE)


def success_rate(episodes: int = 100, seed: int = 0, limit: int = EPISODE_LIMIT, noise: float = 0.3) -> tuple[float, float]:
    """(fraction of episodes reaching their first goal, fraction of first goals in the other room)."""
    task = TwoRoom(resolution=32)
    expert = TwoRoomExpert(seed=seed, noise=noise)
    wins = across = 0
    for episode in range(episodes):
        state = task.reset(episode)
        expert.reset(task, episode)
        across += (state[0] < WALL_X) != (expert.goal[0] < WALL_X)
        for _ in range(limit):
            state = task.step(expert.act(task, state))
            if expert.goals_reached:
                break
        wins += expert.goals_reached > 0
    return wins / episodes, across / episodes


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description="Success rate of the noisy TwoRoom expert")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--limit", type=int, default=EPISODE_LIMIT)
    parser.add_argument("--noise", type=float, default=0.3)
    a = parser.parse_args()
    rate, across = success_rate(a.episodes, a.seed, a.limit, a.noise)
    print(f"tworoom expert: {rate:.1%} of first goals reached within {a.limit} steps "
          f"({across:.0%} of them in the other room), noise {a.noise}")
