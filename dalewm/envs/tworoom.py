"""TwoRoom: a dot moving between two rooms through one door (numpy, vectorised).

Geometry (world units = pixels of the 224 x 224 field, y down): a vertical wall of thickness 10
centred at x = 112 (x in [107, 117]) with one door of half-width 14 centred at y = 112 (the wall is
open for y in (98, 126)); the agent is a disc of radius 7. A raw action ``a`` moves the agent by
5 * clip(a, -1, 1) per step.

Collisions slide: the agent first moves freely, is clamped into the field (its disc stays inside
[0, 224]^2) and is then pushed out of each wall piece along the shortest way, so a move into the wall
keeps its tangential part (the agent slides along the wall, or round the door's corners) and its
disc never overlaps the wall. A step (at most 5 units per axis) cannot tunnel: a wall piece plus
the agent's radius is 24 units thick. The push-out keeps a 1e-6 skin so that rounding never leaves
the disc touching the wall.

State = task state = agent (x, y), float64. ``step_batch`` steps many states at once (the oracle
planner rolls out hundreds of candidates); ``step`` does the same IEEE operations in Python floats
(numpy's per-call cost dominates on one row), so both give the same bits.
There is no goal marker: TwoRoom goals are images of other states.
"""

from __future__ import annotations

import math

import numpy as np

from dalewm.envs import render as rz
from dalewm.envs.base import check_action, check_state, check_states

WORLD_SIZE = 224.0
WALL_X = 112.0
WALL_HALF_THICKNESS = 5.0
DOOR_Y = 112.0
DOOR_HALF_WIDTH = 14.0
AGENT_RADIUS = 7.0
STEP_SIZE = 5.0
SUCCESS_DISTANCE = 16.0
_SKIN = 1e-6

# The wall's two pieces as boxes (x0, y0, x1, y1): above and below the door.
WALL_BOXES = (
    (WALL_X - WALL_HALF_THICKNESS, 0.0, WALL_X + WALL_HALF_THICKNESS, DOOR_Y - DOOR_HALF_WIDTH),
    (WALL_X - WALL_HALF_THICKNESS, DOOR_Y + DOOR_HALF_WIDTH, WALL_X + WALL_HALF_THICKNESS, WORLD_SIZE),
)

BACKGROUND = (242.0, 242.0, 236.0)
WALL_COLOUR = (70.0, 70.0, 80.0)
AGENT_COLOUR = (220.0, 50.0, 40.0)


def distance_to_wall(xy: np.ndarray) -> np.ndarray:
    """Distance from agent centres (N, 2) to the nearest wall piece (0 inside one)."""
    xy = np.asarray(xy, dtype=np.float64)
    out = np.full(xy.shape[0], np.inf)
    for x0, y0, x1, y1 in WALL_BOXES:
        dx = np.maximum(np.maximum(x0 - xy[:, 0], xy[:, 0] - x1), 0.0)
        dy = np.maximum(np.maximum(y0 - xy[:, 1], xy[:, 1] - y1), 0.0)
        out = np.minimum(out, np.sqrt(dx * dx + dy * dy))
    return out


def _push_out(x: np.ndarray, y: np.ndarray, box: tuple[float, float, float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Move centres whose disc overlaps ``box`` to the nearest position where it does not."""
    x0, y0, x1, y1 = box
    r = AGENT_RADIUS + _SKIN
    qx = np.clip(x, x0, x1)
    qy = np.clip(y, y0, y1)
    dx, dy = x - qx, y - qy
    d = np.sqrt(dx * dx + dy * dy)
    outside = d > 0.0
    hit = outside & (d < r)
    scale = np.where(hit, r / np.where(outside, d, 1.0), 1.0)
    nx = np.where(hit, qx + dx * scale, x)
    ny = np.where(hit, qy + dy * scale, y)
    # A centre inside the box itself (not reachable in one step from free space, but handled):
    # out through the nearest side.
    inside = ~outside
    if np.any(inside):
        gaps = np.stack([x - x0, x1 - x, y - y0, y1 - y])  # distance to each side
        side = np.argmin(gaps, axis=0)
        nx = np.where(inside & (side == 0), x0 - r, nx)
        nx = np.where(inside & (side == 1), x1 + r, nx)
        ny = np.where(inside & (side == 2), y0 - r, ny)
        ny = np.where(inside & (side == 3), y1 + r, ny)
    return nx, ny


def _push_out_one(x: float, y: float, box: tuple[float, float, float, float]) -> tuple[float, float]:
    """``_push_out`` for one position in Python floats: the same operations, so the same bits."""
    x0, y0, x1, y1 = box
    r = AGENT_RADIUS + _SKIN
    qx = min(max(x, x0), x1)
    qy = min(max(y, y0), y1)
    dx, dy = x - qx, y - qy
    d = math.sqrt(dx * dx + dy * dy)
    if d > 0.0:
        if d < r:
            scale = r / d
            return qx + dx * scale, qy + dy * scale
        return x, y
    gaps = (x - x0, x1 - x, y - y0, y1 - y)
    side = gaps.index(min(gaps))
    return ((x0 - r, y), (x1 + r, y), (x, y0 - r), (x, y1 + r))[side]


def _step_one(x: float, y: float, ax: float, ay: float) -> tuple[float, float]:
    """``TwoRoom.step_batch`` for one state in Python floats (numpy costs ~20x more on one row)."""
    ax = min(max(ax, -1.0), 1.0)
    ay = min(max(ay, -1.0), 1.0)
    lo, hi = AGENT_RADIUS, WORLD_SIZE - AGENT_RADIUS
    x = min(max(x + STEP_SIZE * ax, lo), hi)
    y = min(max(y + STEP_SIZE * ay, lo), hi)
    for box in WALL_BOXES:
        x, y = _push_out_one(x, y, box)
    return x, y


class TwoRoom:
    """The TwoRoom task (geometry and collision rule in the module docstring).

    Raw actions are clipped to [-1, 1]^2 (5 world units per unit of action); wrong shapes or NaN
    raise ValueError.
    """

    name = "tworoom"
    state_dim = 2
    task_state_dim = 2
    action_dim = 2

    def __init__(self, resolution: int = 224):
        self.raster = rz.raster_for(resolution, WORLD_SIZE)
        self.resolution = self.raster.resolution
        self.action_low = -np.ones(2)
        self.action_high = np.ones(2)
        self._xy = np.array([56.0, 112.0])

    def reset(self, seed: int) -> np.ndarray:
        """The agent uniformly in free space (field minus the wall grown by the agent radius)."""
        rng = np.random.default_rng(seed)
        self._xy = sample_free(rng, 1)[0]
        return self.get_state()

    def get_state(self) -> np.ndarray:
        return self._xy.copy()

    def set_state(self, state: np.ndarray) -> None:
        self._xy = check_state(self.name, state, self.state_dim).copy()

    def step(self, raw_action: np.ndarray) -> np.ndarray:
        a = check_action(self.name, raw_action, self.action_low, self.action_high)
        self._xy = np.array(_step_one(float(self._xy[0]), float(self._xy[1]), float(a[0]), float(a[1])))
        return self.get_state()

    def step_batch(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Step N states (N, 2) by N raw actions (N, 2) at once; clips actions, does not touch the task."""
        s = np.asarray(states, dtype=np.float64)
        a = np.asarray(actions, dtype=np.float64)
        if s.ndim != 2 or s.shape[1] != 2 or a.shape != s.shape:
            raise ValueError(f"{self.name}: step_batch needs states and actions of shape (N, 2), "
                             f"got {s.shape} and {a.shape}")
        if not (np.all(np.isfinite(s)) and np.all(np.isfinite(a))):
            raise ValueError(f"{self.name}: step_batch got NaN or Inf in states or actions")
        a = np.clip(a, -1.0, 1.0)
        lo, hi = AGENT_RADIUS, WORLD_SIZE - AGENT_RADIUS
        x = np.clip(s[:, 0] + STEP_SIZE * a[:, 0], lo, hi)
        y = np.clip(s[:, 1] + STEP_SIZE * a[:, 1], lo, hi)
        for box in WALL_BOXES:
            x, y = _push_out(x, y, box)
        return np.stack([x, y], axis=1)

    def _static(self) -> np.ndarray:
        def build() -> np.ndarray:
            img = rz.blank(self.raster, BACKGROUND)
            for x0, y0, x1, y1 in WALL_BOXES:
                rz.draw_rect(img, self.raster, x0, y0, x1, y1, WALL_COLOUR)
            return img

        return rz.cached_layer(("tworoom", self.resolution), build)

    def render_state(self, state: np.ndarray) -> np.ndarray:
        s = check_state(self.name, state, self.state_dim)
        img = self._static().copy()
        rz.draw_circle(img, self.raster, s[0], s[1], AGENT_RADIUS, AGENT_COLOUR)
        return img

    def render(self) -> np.ndarray:
        return self.render_state(self._xy)

    def task_state_batch(self, states: np.ndarray) -> np.ndarray:
        """``task_state`` of every row of (N, state_dim) at once."""
        return check_states(self.name, states, self.state_dim).copy()

    def task_state(self, state: np.ndarray) -> np.ndarray:
        return check_state(self.name, state, self.state_dim).copy()

    def success(self, state: np.ndarray, goal_state: np.ndarray) -> bool:
        """Agent within 16 units of the goal position."""
        return self.task_cost(state, goal_state) < SUCCESS_DISTANCE

    def task_cost(self, state: np.ndarray, goal_state: np.ndarray) -> float:
        s = check_state(self.name, state, self.state_dim)
        g = check_state(self.name, goal_state, self.state_dim)
        return float(np.linalg.norm(s - g))

    def close(self) -> None:
        """Nothing to release."""


def sample_free(rng: np.random.Generator, n: int, room: int = 0) -> np.ndarray:
    """``n`` positions uniform in free space (``room`` -1 / +1: only that room, door passage excluded)."""
    out = np.empty((0, 2))
    lo, hi = AGENT_RADIUS, WORLD_SIZE - AGENT_RADIUS
    while out.shape[0] < n:
        xy = rng.uniform(lo, hi, size=(2 * n + 4, 2))
        keep = distance_to_wall(xy) >= AGENT_RADIUS + _SKIN
        if room:
            side = WALL_X + room * (WALL_HALF_THICKNESS + AGENT_RADIUS)
            keep &= (xy[:, 0] - side) * room >= 0.0
        out = np.concatenate([out, xy[keep]])
    return out[:n]
