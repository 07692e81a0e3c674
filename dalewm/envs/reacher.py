"""Reacher: dm-control's two-link planar reacher with a joint-position goal (SPEC section 3).

The physics is dm-control's ``reacher`` model (the ``easy`` and ``hard`` variants differ only in the
size of dm-control's target sphere, which plays no part here). The goal is a pair of joint angles,
given as a goal *state*: success is a maximum wrapped joint error below 0.05 rad, and the real cost
is the L2 norm of the same wrapped joint difference, so the cost is zero exactly where the error is
zero and shrinks with it. The shoulder hinge is unlimited (its angle may leave [-pi, pi) after full
turns), so every angle comparison is wrapped; the wrist is limited to +-160 degrees.

Dynamics: a raw action in [-1, 1]^2 (out-of-range values are clipped) drives the two motors, held
for 2 physics steps of 0.02 s (action repeat 2: one raw step is 0.04 s). Contacts are disabled in the
model, so dm-control's target sphere never touches the arm; it is hidden in every frame (its random
position is not our goal), so a frame depends only on the arm and the goal image of a goal state
shows the arm at the goal angles.

State (``get_state``, float64, 9 values; MuJoCo's ``mj_getState`` order):
    [0] time, [1] shoulder angle, [2] wrist angle, [3:5] joint velocities,
    [5:7] constraint-solver warm start, [7:9] motor controls.
The task state (``task_state``) is the 2 joint angles, the shoulder wrapped to [-pi, pi).
"""

from __future__ import annotations

from dalewm.envs import mujoco_gl  # noqa: I001 - sets MUJOCO_GL before MuJoCo is imported

import mujoco
import numpy as np
from dm_control.suite import reacher as dm_reacher
from dm_control.suite.utils import randomizers

from dalewm.envs.base import check_action, check_state, check_states, wrap_angle
from dalewm.envs.mujoco_task import MujocoTask

# Everything that determines the next step and frame; MuJoCo packs it in this fixed order.
STATE_SPEC = int(
    mujoco.mjtState.mjSTATE_FULLPHYSICS | mujoco.mjtState.mjSTATE_WARMSTART | mujoco.mjtState.mjSTATE_CTRL
)
JOINT_ANGLES = slice(1, 3)
SUCCESS_TOLERANCE = 0.05  # rad, max wrapped joint error
ACTION_REPEAT = 2
CAMERA = "fixed"
_HIDDEN_GROUP = 3  # a geom group that mujoco.MjvOption does not draw by default


class Reacher(MujocoTask):
    """One dm-control reacher simulator with the task protocol of ``dalewm.envs.base``."""

    name = "reacher"
    task_state_dim = 2
    action_dim = 2

    def __init__(self, resolution: int = 64, fast_render: bool = True):
        self.resolution = int(resolution)
        self.action_low = -np.ones(2)
        self.action_high = np.ones(2)
        self._physics = dm_reacher.Physics.from_xml_string(*dm_reacher.get_model_and_assets())
        self._model = self._physics.model.ptr
        self._data = self._physics.data.ptr
        self._state_spec = STATE_SPEC
        self._model.geom_group[self._model.geom("target").id] = _HIDDEN_GROUP
        self.state_dim = int(mujoco.mj_stateSize(self._model, STATE_SPEC))
        self._renderer = mujoco_gl.FrameRenderer(self._model, self.resolution, CAMERA, fast=fast_render)
        self.reset(0)

    # --- simulator state -------------------------------------------------------------------
    def reset(self, seed: int) -> np.ndarray:
        """dm-control's start distribution: shoulder uniform in [-pi, pi], wrist uniform in its range, at rest."""
        mujoco.mj_resetData(self._model, self._data)
        randomizers.randomize_limited_and_rotational_joints(self._physics, np.random.RandomState(int(seed)))
        self._physics.forward()
        return self.get_state()

    def _sync(self) -> None:
        # Derived quantities (body poses for the frame, the fields mj_step2 reads) as after a step.
        self._physics.forward()

    def step(self, raw_action: np.ndarray) -> np.ndarray:
        action = check_action(self.name, raw_action, self.action_low, self.action_high)
        self._data.ctrl[:] = action
        # dm-control's step keeps positions and velocities in sync with qpos/qvel afterwards.
        self._physics.step(ACTION_REPEAT)
        return self.get_state()

    # --- task --------------------------------------------------------------------------------
    def task_state_batch(self, states: np.ndarray) -> np.ndarray:
        """``task_state`` of every row of (N, state_dim) at once."""
        q = check_states(self.name, states, self.state_dim)[:, JOINT_ANGLES]
        return np.stack([wrap_angle(q[:, 0]), q[:, 1]], axis=1)

    def task_state(self, state: np.ndarray) -> np.ndarray:
        """The shoulder and wrist angles, the shoulder wrapped to [-pi, pi)."""
        q = check_state(self.name, state, self.state_dim)[JOINT_ANGLES]
        return np.array([wrap_angle(q[0]), q[1]], dtype=np.float64)

    def joint_error(self, state: np.ndarray, goal_state: np.ndarray) -> np.ndarray:
        """Per-joint wrapped angle difference, state minus goal."""
        return wrap_angle(self.task_state(state) - self.task_state(goal_state))

    def success(self, state: np.ndarray, goal_state: np.ndarray) -> bool:
        return bool(np.max(np.abs(self.joint_error(state, goal_state))) < SUCCESS_TOLERANCE)

    def task_cost(self, state: np.ndarray, goal_state: np.ndarray) -> float:
        """Unweighted L2 norm of the wrapped joint-angle difference."""
        return float(np.linalg.norm(self.joint_error(state, goal_state)))

    def with_joint_angles(self, state: np.ndarray, angles) -> np.ndarray:
        """A copy of ``state`` with the two joint angles replaced (velocities kept): a hand-made goal."""
        out = check_state(self.name, state, self.state_dim).copy()
        out[JOINT_ANGLES] = np.asarray(angles, dtype=np.float64)
        return check_state(self.name, out, self.state_dim)
