"""PushT: push a T-shaped block to a goal pose with a round kinematic pusher (pymunk 7 physics).

The physics follows gym-pusht / diffusion-policy's PushT: a 512 x 512 workspace, zero gravity,
``space.damping = 0``, the agent a KINEMATIC circle of radius 15 whose velocity a PD controller
drives toward a target, and a dynamic T block (mass 1, scale 30, length 4, gym-pusht's centre of
gravity and moment of inertia 3000). Control runs at 10 Hz with 10 PD substeps (dt 0.01, kp 100,
kv 20): ``agent.velocity += (kp * (target - pos) + kv * (0 - vel)) * dt; space.step(dt)``.

Differences from gym-pusht, each needed for an exact 7-D state or a usable task:

* Actions are relative: raw action ``a`` in [-1, 1]^2 (out-of-range values are clipped), target =
  agent position + 100 a, clipped to the workspace [0, 512]^2.
* The T's vertices are shifted so that the block's body origin is its centre of gravity (gym-pusht's
  CoG, 45 units from the top edge of the bar along the stem): "block x, y" is the CoG position, and
  pymunk's position/angle setters and getters round-trip bit for bit (angle is set first).
* Every contact step runs in a freshly built pymunk space with a freshly built block at rest. No
  cached contact arbiter (warm-started impulse), spatial-index history, shape id or pending
  position-correction bias survives from one step to the next, so the 7-D state determines the
  future. With damping 0 pymunk multiplies velocities by 0 at every substep and the block moves only
  while pushed; what is lost is the block's residual velocity at a step boundary, which gym-pusht
  integrates for one more substep. (With gym-pusht's persistent space, a 7-D snapshot restored
  into a fresh space gave a different next step in 239 of 300 steps of a pushing trajectory.)
* The agent's trajectory is computed in Python floats (a kinematic body ignores contacts) and fed to
  pymunk substep by substep. When no contact is possible during a step (the agent stays clear of
  the block, the block far from the walls) pymunk is skipped: the numbers are the same, since the
  block cannot move.
* The walls have gym-pusht's inner faces (7 and 504; drawn as its thin lines) but are 200 units
  thick in the physics: the kinematic agent can squeeze the block 90+ units into a wall, through
  gym-pusht's 4-unit walls and out of the workspace for good.

Contact friction: gym-pusht sets ``friction = 1`` on the *bodies*, which pymunk ignores (friction is a
shape property), so its contacts are frictionless. That is the default here (``contact_friction=0.0``);
``contact_friction=1.0`` gives the physics the gym-pusht code seems to intend.

State (7-D float64): agent x, y; block x, y (CoG); block angle (radians, continuous as pymunk
accumulates it, not wrapped); agent vx, vy (world units per second). The task state is the same
vector. The goal T (256, 256, pi/4) is drawn in light green on every frame; its CoG is at (256, 256)
(gym-pusht puts the bar's top edge there instead).
"""

from __future__ import annotations

import math

import numpy as np
import pymunk

from dalewm.envs import render as rz
from dalewm.envs.base import check_action, check_state, check_states, wrap_angle
from dalewm.envs.real_costs import AGENT, BLOCK, PAPER, POSE

WORLD_SIZE = 512.0
AGENT_RADIUS = 15.0
BLOCK_MASS = 1.0
BLOCK_SCALE = 30.0
BLOCK_LENGTH = 4.0
DT = 0.01
SUBSTEPS = 10
KP = 100.0
KV = 20.0
ACTION_SCALE = 100.0
GOAL_POSE = (256.0, 256.0, math.pi / 4)
SUCCESS_POSITION = 20.0
SUCCESS_ANGLE = math.pi / 9
# gym-pusht's walls: segments at x, y = 5 and 506 with radius 2, so the inner faces are at 7 and 504.
WALL_LINES = (((5.0, 506.0), (5.0, 5.0)), ((5.0, 5.0), (506.0, 5.0)),
              ((506.0, 5.0), (506.0, 506.0)), ((5.0, 506.0), (506.0, 506.0)))
WALL_LINE_RADIUS = 2.0
WALL_FACE_LO, WALL_FACE_HI = 7.0, 504.0
# Physics walls: the same inner faces, but 200 units thick (segments of radius 100 lying outside the
# workspace), because the kinematic agent can squeeze the block 90+ units into a wall and push it
# through gym-pusht's 4-unit walls, out of the workspace for good.
WALL_RADIUS = 100.0
_LO, _HI = WALL_FACE_LO - WALL_RADIUS, WALL_FACE_HI + WALL_RADIUS
WALL_SEGMENTS = (((_LO, _HI), (_LO, _LO)), ((_LO, _LO), (_HI, _LO)),
                 ((_HI, _LO), (_HI, _HI)), ((_LO, _HI), (_HI, _HI)))

_S, _L = BLOCK_SCALE, BLOCK_LENGTH
# gym-pusht's T in its body frame (origin at the middle of the bar's top edge, stem along +y) ...
_GYM_BAR = ((-_L * _S / 2, _S), (_L * _S / 2, _S), (_L * _S / 2, 0.0), (-_L * _S / 2, 0.0))
_GYM_STEM = ((-_S / 2, _S), (-_S / 2, _L * _S), (_S / 2, _L * _S), (_S / 2, _S))
# ... its centre of gravity (the mean of the two shapes' centroids) and moment (gym-pusht adds the
# bar's moment twice) ...
COG_OFFSET = 0.5 * (_S / 2 + (_S + _L * _S) / 2)  # 45: CoG on the stem axis, below the bar's top edge
BLOCK_MOMENT = 2.0 * pymunk.moment_for_poly(BLOCK_MASS, _GYM_BAR)
# ... and the same T shifted so that the CoG is the body origin.
BAR = tuple((x, y - COG_OFFSET) for x, y in _GYM_BAR)
STEM = tuple((x, y - COG_OFFSET) for x, y in _GYM_STEM)
# Axis-aligned boxes (centre x, centre y, half width, half height) of the two parts, CoG frame.
BAR_BOX = (0.0, _S / 2 - COG_OFFSET, _L * _S / 2, _S / 2)
STEM_BOX = (0.0, (_S + _L * _S) / 2 - COG_OFFSET, _S / 2, (_L * _S - _S) / 2)
BLOCK_RADIUS = max(math.hypot(x, y) for x, y in BAR + STEM)  # bounding circle about the CoG
# For drawing, the stem reaches 5 units into the bar so that the union shows no seam.
_STEM_DRAW = np.array([(x, y - 5.0 if y == STEM[0][1] else y) for x, y in STEM])


def _t_moments() -> tuple[tuple[float, float], float]:
    """The T's area centroid (body frame) and polar radius of gyration about that centroid.

    The T is the union of two disjoint rectangles (bar and stem), each of uniform density, so both
    moments are exact sums of rectangle moments.
    """
    area = sx = sy = sxx = 0.0
    for cx, cy, hx, hy in (BAR_BOX, STEM_BOX):
        a = 4.0 * hx * hy
        area += a
        sx += a * cx
        sy += a * cy
        sxx += a * (cx * cx + cy * cy + (hx * hx + hy * hy) / 3.0)  # E|p|^2 of the rectangle, times a
    mx, my = sx / area, sy / area
    return (mx, my), math.sqrt(sxx / area - mx * mx - my * my)


T_CENTROID, T_GYRATION = _t_moments()
"""Area centroid of the T in the CoG body frame, and its polar radius of gyration (world units)."""
_BAR_DRAW = np.array(BAR)

BACKGROUND = (255.0, 255.0, 255.0)   # white
GOAL_COLOUR = (144.0, 238.0, 144.0)  # LightGreen
WALL_COLOUR = (211.0, 211.0, 211.0)  # LightGray
BLOCK_COLOUR = (119.0, 136.0, 153.0)  # LightSlateGray
AGENT_COLOUR = (65.0, 105.0, 225.0)  # RoyalBlue

_CONTACT_MARGIN = 1.0  # world units of clearance beyond which the agent certainly does not touch the T
_WALL_MARGIN = 30.0    # slack for the block's motion in one step beyond the agent's path length


def block_polygons(x: float, y: float, angle: float, parts=(_BAR_DRAW, _STEM_DRAW)) -> list[np.ndarray]:
    """The T's parts in world coordinates for a CoG pose."""
    c, s = math.cos(angle), math.sin(angle)
    rot = np.array([[c, s], [-s, c]])  # row vectors: v @ rot = R(angle) v
    return [np.asarray(p) @ rot + (x, y) for p in parts]


def agent_path(ax: float, ay: float, vx: float, vy: float, tx: float, ty: float) -> list[tuple[float, float, float, float]]:
    """The agent's (x, y, vx, vy) after each PD substep toward target (tx, ty).

    The same arithmetic as gym-pusht's loop (velocity update, then pymunk's position integration
    ``p += v * dt``); a kinematic body is not moved by contacts, so this is its exact trajectory.
    """
    out = []
    for _ in range(SUBSTEPS):
        vx = vx + (KP * (tx - ax) + KV * (0.0 - vx)) * DT
        vy = vy + (KP * (ty - ay) + KV * (0.0 - vy)) * DT
        ax = ax + vx * DT
        ay = ay + vy * DT
        out.append((ax, ay, vx, vy))
    return out


def _distance_to_block(px: float, py: float, bx: float, by: float, c: float, s: float) -> float:
    """Distance from a world point to the T (0 inside)."""
    dx, dy = px - bx, py - by
    lx, ly = c * dx + s * dy, -s * dx + c * dy  # block frame
    best = math.inf
    for cx, cy, hx, hy in (BAR_BOX, STEM_BOX):
        qx = max(abs(lx - cx) - hx, 0.0)
        qy = max(abs(ly - cy) - hy, 0.0)
        best = min(best, math.hypot(qx, qy))
    return best


def contact_possible(start: tuple[float, float], path, bx: float, by: float, angle: float) -> bool:
    """Whether the agent can touch the block at any substep of ``path`` (the block standing still).

    Chipmunk detects contacts only at substep ends and only at distance <= 0, so clearance of
    ``_CONTACT_MARGIN`` at every substep end rules contacts out.
    """
    reach = BLOCK_RADIUS + AGENT_RADIUS + _CONTACT_MARGIN
    pts = [start] + [(p[0], p[1]) for p in path]
    near = [(px, py) for px, py in pts if (px - bx) ** 2 + (py - by) ** 2 < reach * reach]
    if not near:
        return False
    c, s = math.cos(angle), math.sin(angle)
    lim = AGENT_RADIUS + _CONTACT_MARGIN
    return any(_distance_to_block(px, py, bx, by, c, s) < lim for px, py in near)


def walls_in_reach(bx: float, by: float, travel: float) -> list[int]:
    """Indices of the wall segments the block can reach this step (it moves at most ``travel`` + slack)."""
    lo = WALL_FACE_LO + BLOCK_RADIUS + travel + _WALL_MARGIN
    hi = WALL_FACE_HI - BLOCK_RADIUS - travel - _WALL_MARGIN
    out = []
    if bx < lo:
        out.append(0)
    if by < lo:
        out.append(1)
    if bx > hi:
        out.append(2)
    if by > hi:
        out.append(3)
    return out


def simulate_step_reference(state: tuple, path, friction: float, walls: list[int]) -> tuple[float, float, float]:
    """One control step in a fresh pymunk space through pymunk's public API; returns the block pose.

    ``state`` is the 7-tuple at the start of the step and ``path`` the agent's substep trajectory
    (``agent_path``); before each substep the agent is put at its previous substep position with the
    substep's velocity, so pymunk integrates it to the next point of the path. The dynamic shapes
    are added before the walls so that their shape ids (and so pymunk's internal iteration orders)
    do not depend on which walls are present; walls out of reach produce no collision pairs, so
    leaving them out changes no number.
    """
    ax, ay, bx, by, ba = state[:5]
    space = pymunk.Space()
    space.solver_mode = pymunk.SolverMode.BASELINE
    space.gravity = (0.0, 0.0)
    space.damping = 0.0
    agent = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
    agent.position = (ax, ay)
    circle = pymunk.Circle(agent, AGENT_RADIUS)
    circle.friction = friction
    block = pymunk.Body(BLOCK_MASS, BLOCK_MOMENT)
    block.angle = ba  # angle before position (pymunk rotates about the CoG; here the CoG is the origin)
    block.position = (bx, by)
    bar, stem = pymunk.Poly(block, BAR), pymunk.Poly(block, STEM)
    bar.friction = stem.friction = friction
    space.add(agent, circle, block, bar, stem)
    for i in walls:
        seg = pymunk.Segment(space.static_body, *WALL_SEGMENTS[i], WALL_RADIUS)
        seg.friction = friction
        space.add(seg)
    px, py = ax, ay
    for qx, qy, vx, vy in path:
        agent.position = (px, py)
        agent.velocity = (vx, vy)
        space.step(DT)
        px, py = qx, qy
    pos = block.position
    return pos.x, pos.y, block.angle


def _simulate_step_cffi(state: tuple, path, friction: float, walls: list[int]) -> tuple[float, float, float]:
    """``simulate_step_reference`` made of the same Chipmunk calls through pymunk's cffi binding.

    pymunk's Python layer costs several times the physics here (object wrappers, finalisers, a
    ``__setattr__`` hook on every property), and a step builds and frees a whole space; calling the
    binding directly makes a contact step about five times cheaper. The tests check that both give
    the same bits.
    """
    ax, ay, bx, by, ba = state[:5]
    cp = _cp
    space = cp.cpSpaceNew()
    null = _ffi.NULL
    agent = block = null
    shapes = []
    try:
        cp.cpSpaceSetContactSolver(space, cp.CP_CONTACT_SOLVER_BASELINE)
        cp.cpSpaceSetGravity(space, (0.0, 0.0))
        cp.cpSpaceSetDamping(space, 0.0)
        agent = cp.cpBodyNewKinematic()
        cp.cpBodySetPosition(agent, (ax, ay))
        circle = cp.cpCircleShapeNew(agent, AGENT_RADIUS, (0.0, 0.0))
        shapes.append(circle)
        cp.cpShapeSetFriction(circle, friction)
        block = cp.cpBodyNew(BLOCK_MASS, BLOCK_MOMENT)
        cp.cpBodySetAngle(block, ba)
        cp.cpBodySetPosition(block, (bx, by))
        bar = cp.cpPolyShapeNew(block, 4, _BAR_CDATA, _IDENTITY, 0.0)
        shapes.append(bar)
        stem = cp.cpPolyShapeNew(block, 4, _STEM_CDATA, _IDENTITY, 0.0)
        shapes.append(stem)
        cp.cpShapeSetFriction(bar, friction)
        cp.cpShapeSetFriction(stem, friction)
        cp.cpSpaceAddBody(space, agent)
        cp.cpSpaceAddShape(space, circle)
        cp.cpSpaceAddBody(space, block)
        cp.cpSpaceAddShape(space, bar)
        cp.cpSpaceAddShape(space, stem)
        static = cp.cpSpaceGetStaticBody(space)
        for i in walls:
            (x0, y0), (x1, y1) = WALL_SEGMENTS[i]
            seg = cp.cpSegmentShapeNew(static, (x0, y0), (x1, y1), WALL_RADIUS)
            shapes.append(seg)
            cp.cpShapeSetFriction(seg, friction)
            cp.cpSpaceAddShape(space, seg)
        px, py = ax, ay
        for qx, qy, vx, vy in path:
            cp.cpBodySetPosition(agent, (px, py))
            cp.cpBodySetVelocity(agent, (vx, vy))
            cp.cpSpaceStep(space, DT)
            px, py = qx, qy
        pos = cp.cpBodyGetPosition(block)
        return pos.x, pos.y, cp.cpBodyGetAngle(block)
    finally:
        for sh in shapes:
            if cp.cpShapeGetSpace(sh) != null:
                cp.cpSpaceRemoveShape(space, sh)
            cp.cpShapeFree(sh)
        for body in (agent, block):
            if body != null:
                if cp.cpBodyGetSpace(body) != null:
                    cp.cpSpaceRemoveBody(space, body)
                cp.cpBodyFree(body)
        cp.cpSpaceFree(space)


try:  # pymunk's own cffi binding (private module, present in pymunk 6 and 7)
    from pymunk._chipmunk_cffi import ffi as _ffi, lib as _cp

    _BAR_CDATA = _ffi.new("cpVect[]", BAR)
    _STEM_CDATA = _ffi.new("cpVect[]", STEM)
    _IDENTITY = (1.0, 0.0, 0.0, 1.0, 0.0, 0.0)
    simulate_step = _simulate_step_cffi
except (ImportError, AttributeError):  # a pymunk without it: same numbers, slower
    simulate_step = simulate_step_reference


def block_embedding(states: np.ndarray) -> np.ndarray:
    """(N, 7) states -> (N, 4): the T's area centroid (x, y) and T_GYRATION * (cos, sin) of its angle.

    For two poses, the L2 distance of their embeddings is exactly the RMS distance between
    corresponding points of the T (uniform over its area): with x_p = c + R p, the mean of
    |x_p - x'_p|^2 depends on the T only through its first and second area moments, and those are
    the centroid term and 2 (1 - cos d_angle) T_GYRATION^2.
    """
    st = np.asarray(states, dtype=np.float64)
    c, s = np.cos(st[:, 4]), np.sin(st[:, 4])
    mx, my = T_CENTROID
    # The body frame maps to the world by v @ [[c, s], [-s, c]] (as block_polygons draws it).
    cx = st[:, 2] + mx * c - my * s
    cy = st[:, 3] + mx * s + my * c
    return np.stack([cx, cy, T_GYRATION * c, T_GYRATION * s], axis=1)


POSE_LATENT_DIM = 6
"""Width of ``pose_latent``: agent x, y and the T's 4-D ``block_embedding``."""


def pose_latent(states: np.ndarray) -> np.ndarray:
    """(N, 7) -> (N, 6): agent x, y and ``block_embedding``; ``pose_latent_distance`` of two of these
    is the pose cost (the oracle planner's latent on PushT)."""
    st = np.asarray(states, dtype=np.float64)
    return np.concatenate([st[:, :2], block_embedding(st)], axis=1)


def pose_latent_distance(a, b):
    """The pose cost between pose latents (..., 6), numpy arrays or torch tensors alike."""
    d = a - b
    return ((d[..., :2] ** 2).sum(-1)) ** 0.5 + ((d[..., 2:] ** 2).sum(-1)) ** 0.5


def block_cost_batch(states: np.ndarray, goal_states: np.ndarray) -> np.ndarray:
    """The pose cost's T term alone: RMS distance between corresponding points of the T (px)."""
    return np.linalg.norm(block_embedding(states) - block_embedding(goal_states), axis=1)


def agent_cost_batch(states: np.ndarray, goal_states: np.ndarray) -> np.ndarray:
    """The pose cost's agent term alone: distance of the agent positions (px)."""
    st, g = np.asarray(states, dtype=np.float64), np.asarray(goal_states, dtype=np.float64)
    return np.linalg.norm(st[:, :2] - g[:, :2], axis=1)


def pose_cost_batch(states: np.ndarray, goal_states: np.ndarray) -> np.ndarray:
    """PushT's pose cost of every row, in pixels: ||agent - goal agent|| + RMS T-point distance.

    Both terms are distances in the workspace's units, so rotation is weighed by the T's own
    geometry (a quarter turn in place moves its points by 62 px RMS) and velocity,
    which the success rule ignores, does not enter.
    """
    return pose_latent_distance(pose_latent(states), pose_latent(goal_states))


class PushT:
    """The PushT task (see the module docstring for physics, state and conventions).

    Raw actions are relative moves in [-1, 1]^2 (the PD target is the agent position + 100 a, then
    clipped to the workspace); out-of-range actions are clipped to the box, wrong shapes or NaN raise
    ValueError. ``set_state`` is exact: after it, ``get_state`` returns the same bits and the next
    ``step`` and ``render`` equal those of the simulator that produced the state.
    """

    name = "pusht"
    state_dim = 7
    task_state_dim = 7
    action_dim = 2
    goal_pose = GOAL_POSE

    def __init__(self, resolution: int = 224, contact_friction: float = 0.0):
        self.raster = rz.raster_for(resolution, WORLD_SIZE)
        self.resolution = self.raster.resolution
        self.contact_friction = float(contact_friction)
        self.action_low = -np.ones(2)
        self.action_high = np.ones(2)
        self._s = (256.0, 400.0, 256.0, 300.0, 0.0, 0.0, 0.0)

    # -- state -------------------------------------------------------------------------------
    def reset(self, seed: int) -> np.ndarray:
        """gym-pusht's random start: agent in [50, 450]^2, block CoG in [100, 400]^2, angle in
        [-pi, pi), agent at rest and clear of the block (resampled until it is)."""
        rng = np.random.default_rng(seed)
        while True:
            ax, ay = rng.uniform(50.0, 450.0, size=2)
            bx, by = rng.uniform(100.0, 400.0, size=2)
            ba = rng.uniform(-math.pi, math.pi)
            c, s = math.cos(ba), math.sin(ba)
            if _distance_to_block(ax, ay, bx, by, c, s) > AGENT_RADIUS + 5.0:
                break
        self._s = (float(ax), float(ay), float(bx), float(by), float(ba), 0.0, 0.0)
        return self.get_state()

    def get_state(self) -> np.ndarray:
        return np.array(self._s, dtype=np.float64)

    def set_state(self, state: np.ndarray) -> None:
        self._s = tuple(float(v) for v in check_state(self.name, state, self.state_dim))

    def step(self, raw_action: np.ndarray) -> np.ndarray:
        a = check_action(self.name, raw_action, self.action_low, self.action_high)
        self._s = self._advance(self._s, float(a[0]), float(a[1]))
        return self.get_state()

    def _advance(self, st: tuple, a0: float, a1: float) -> tuple:
        """The state after one control step with (clipped) action (a0, a1) from state tuple ``st``."""
        ax, ay, bx, by, ba, vx, vy = st
        tx = min(max(ax + a0 * ACTION_SCALE, 0.0), WORLD_SIZE)
        ty = min(max(ay + a1 * ACTION_SCALE, 0.0), WORLD_SIZE)
        path = agent_path(ax, ay, vx, vy, tx, ty)
        travel = sum(math.hypot(q[0] - p[0], q[1] - p[1]) for p, q in zip([(ax, ay)] + path, path))
        walls = walls_in_reach(bx, by, travel)
        if walls or contact_possible((ax, ay), path, bx, by, ba):
            bx, by, ba = simulate_step(st, path, self.contact_friction, walls)
        end = path[-1]
        return (end[0], end[1], bx, by, ba, end[2], end[3])

    # -- rendering ---------------------------------------------------------------------------
    def _static(self) -> np.ndarray:
        def build() -> np.ndarray:
            img = rz.blank(self.raster, BACKGROUND)
            rz.draw_polygons(img, self.raster, block_polygons(*GOAL_POSE), GOAL_COLOUR)
            r = WALL_LINE_RADIUS
            for (x0, y0), (x1, y1) in WALL_LINES:
                rz.draw_rect(img, self.raster, min(x0, x1) - r, min(y0, y1) - r,
                             max(x0, x1) + r, max(y0, y1) + r, WALL_COLOUR)
            return img

        return rz.cached_layer(("pusht", self.resolution), build)

    def render_state(self, state: np.ndarray) -> np.ndarray:
        s = check_state(self.name, state, self.state_dim)
        img = self._static().copy()
        rz.draw_polygons(img, self.raster, block_polygons(s[2], s[3], s[4]), BLOCK_COLOUR)
        rz.draw_circle(img, self.raster, s[0], s[1], AGENT_RADIUS, AGENT_COLOUR)
        return img

    def render(self) -> np.ndarray:
        return self.render_state(np.array(self._s))

    # -- task --------------------------------------------------------------------------------
    def task_state_batch(self, states: np.ndarray) -> np.ndarray:
        """``task_state`` of every row of (N, state_dim) at once."""
        return check_states(self.name, states, self.state_dim).copy()

    def task_state(self, state: np.ndarray) -> np.ndarray:
        return check_state(self.name, state, self.state_dim).copy()

    def success(self, state: np.ndarray, goal_state: np.ndarray) -> bool:
        """(agent xy, block xy) within 20 (L2 over the four coordinates) and the wrapped block-angle
        error below pi/9."""
        s = check_state(self.name, state, self.state_dim)
        g = check_state(self.name, goal_state, self.state_dim)
        return bool(np.linalg.norm(s[:4] - g[:4]) < SUCCESS_POSITION
                    and abs(float(wrap_angle(s[4] - g[4]))) < SUCCESS_ANGLE)

    def task_cost(self, state: np.ndarray, goal_state: np.ndarray) -> float:
        """Unweighted L2 over all seven coordinates (the paper's pusht_full_state_l2_v1)."""
        s = check_state(self.name, state, self.state_dim)
        g = check_state(self.name, goal_state, self.state_dim)
        return float(np.linalg.norm(s - g))

    real_costs = (PAPER, POSE, BLOCK)
    """The real costs the diagnostics measure against: the paper's 7-D L2, the pose cost and its T term."""
    reference_costs = (AGENT,)
    """Scored like a latent cost beside every rank statistic: what a cost that sees only the agent gets."""

    def pose_cost(self, state: np.ndarray, goal_state: np.ndarray) -> float:
        """Agent-position distance plus the RMS distance between corresponding points of the T at the
        two block poses (pixels; see ``pose_cost_batch``)."""
        s = check_state(self.name, state, self.state_dim)
        g = check_state(self.name, goal_state, self.state_dim)
        return float(pose_cost_batch(s[None], g[None])[0])

    def pose_cost_batch(self, states: np.ndarray, goal_states: np.ndarray) -> np.ndarray:
        return pose_cost_batch(check_states(self.name, states, self.state_dim),
                               check_states(self.name, goal_states, self.state_dim))

    def block_cost_batch(self, states: np.ndarray, goal_states: np.ndarray) -> np.ndarray:
        return block_cost_batch(check_states(self.name, states, self.state_dim),
                                check_states(self.name, goal_states, self.state_dim))

    def agent_cost_batch(self, states: np.ndarray, goal_states: np.ndarray) -> np.ndarray:
        return agent_cost_batch(check_states(self.name, states, self.state_dim),
                                check_states(self.name, goal_states, self.state_dim))

    def block_at_goal(self, state: np.ndarray, goal_pose: tuple = GOAL_POSE) -> bool:
        """The block part of the success rule against a block pose (x, y, angle): position error
        < 20 and wrapped angle error < pi/9. The T goal pose fixes no agent position, so this is
        ``success`` with the goal's agent position equal to the state's own."""
        s = check_state(self.name, state, self.state_dim)
        return bool(math.hypot(s[2] - goal_pose[0], s[3] - goal_pose[1]) < SUCCESS_POSITION
                    and abs(float(wrap_angle(s[4] - goal_pose[2]))) < SUCCESS_ANGLE)

    def close(self) -> None:
        """Nothing to release: the pymunk space lives only inside a step."""
