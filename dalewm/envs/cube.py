"""Cube: OGBench ``cube-single-v0`` (a UR5e arm with a Robotiq gripper and one cube), SPEC section 3.

The simulator is OGBench's own environment from ``gymnasium.make("cube-single-v0", ...)`` (nothing
to download), stepped through its unwrapped ``step`` so that gymnasium's 200-step time limit never
cuts an episode; episode length is the caller's business. It is made in OGBench's
``data_collection`` mode: ``reset(seed)`` draws the arm pose, the cube pose and a goal position for
the cube from the seed alone, the goal going to ``data.mocap_pos[0]`` (the body of OGBench's
translucent target cube). Its appearance is that of OGBench's pixel variant
(``visual-cube-single-v0``: a see-through arm so the cube stays visible, camera ``front_pixels``), but
the environment's own observation (which would render a frame every step) is switched off.

Actions (OGBench's relative end-effector control): a raw action in [-1, 1]^5 (clipped) is scaled to
a displacement of the gripper's pinch point of up to 0.05 m per axis, a yaw change of up to 0.3 rad
and a change of the gripper opening of up to 1 (of its full range), all relative to the current
pose. The target pose is clipped to the workspace box, turned into arm joint targets by a
stateless differential-IK solve, and held by the arm's PD position servos for 25 physics steps of
2 ms (one raw step is 0.05 s).

Task: the diagnostic state is the cube position ``qpos[14:17]``; ``success(state, goal_state)`` is
``||cube xyz - goal cube xyz|| <= 0.04`` m where the goal is the cube position of ``goal_state`` (a
recorded state whose frame is the goal image); ``task_cost`` is that distance. ``goal_xyz(state)``
reads the episode's own goal (the mocap target), which the scripted expert aims for.

Frames depend only on the physical state: OGBench's target marker is fully transparent and its
success colouring is off (``visualize_info=False``), so ``render_state`` of a state shows its cube
where that state has it, the goal image of a goal state included.

State (``get_state``, float64, 76 values in MuJoCo's ``mj_getState`` order; the slice constants
below name the parts): [0] time, [1:22] qpos (arm joints 1:7, gripper joints 7:15, cube position
15:18, cube quaternion 18:22), [22:42] qvel (cube linear and angular velocity 36:42), [42:62] the
constraint solver's warm start, [62:69] actuator controls (6 arm joint targets, gripper),
[69:72] goal position (mocap), [72:76] goal orientation (mocap). OGBench keeps no other state that
affects the future: its IK solver starts from the current joints at every step, and the rest of its
Python attributes feed only its info dictionaries.

Ties: a cube the arm never touches still settles by about 1e-11 m differently under different arm
motions (the constraint solver couples it numerically to the arm), so "no contact" costs agree only to
about 1e-10 m, not bit for bit; compare costs with a tolerance when counting ties.
"""

from __future__ import annotations

from dalewm.envs import mujoco_gl  # noqa: I001 - sets MUJOCO_GL before MuJoCo is imported

import gymnasium
import mujoco
import numpy as np
import ogbench  # noqa: F401 - registers the OGBench environments with gymnasium

from dalewm.envs.base import check_action, check_state, check_states
from dalewm.envs.mujoco_task import MujocoTask

_S = mujoco.mjtState
STATE_SPEC = int(_S.mjSTATE_FULLPHYSICS | _S.mjSTATE_WARMSTART | _S.mjSTATE_CTRL | _S.mjSTATE_MOCAP_POS
                 | _S.mjSTATE_MOCAP_QUAT)
STATE_DIM = 76
# Where things lie in a state vector (checked against the compiled model when a Cube is built).
QPOS = slice(1, 22)
CUBE_XYZ = slice(15, 18)      # qpos[14:17]
CUBE_QUAT = slice(18, 22)     # qpos[17:21], wxyz
CUBE_VEL = slice(36, 42)      # qvel[14:20], linear then angular
GOAL_XYZ = slice(69, 72)      # mocap_pos[0]
GOAL_QUAT = slice(72, 76)     # mocap_quat[0]
SUCCESS_DISTANCE = 0.04  # m
CAMERA = "front_pixels"


def _offset(model: mujoco.MjModel, field: int) -> int:
    """Where ``field`` starts in an ``mj_getState(STATE_SPEC)`` vector (fields are packed in bit order)."""
    return int(mujoco.mj_stateSize(model, STATE_SPEC & (field - 1)))


def _check_layout(model: mujoco.MjModel) -> None:
    """Fail loudly if an OGBench or MuJoCo release changes the scene and so the state layout."""
    qpos, qvel, mocap = (_offset(model, f) for f in (_S.mjSTATE_QPOS, _S.mjSTATE_QVEL, _S.mjSTATE_MOCAP_POS))
    found = (int(mujoco.mj_stateSize(model, STATE_SPEC)), qpos, qpos + model.nq, qvel + 14, mocap,
             model.joint("object_joint_0").qposadr[0], model.nmocap)
    expected = (STATE_DIM, QPOS.start, QPOS.stop, CUBE_VEL.start, GOAL_XYZ.start, 14, 1)
    if found != expected:
        raise RuntimeError(f"cube-single state layout changed: found {found}, expected {expected}")


class Cube(MujocoTask):
    """One OGBench cube-single simulator with the task protocol of ``dalewm.envs.base``."""

    name = "cube"
    task_state_dim = 3
    action_dim = 5

    def __init__(self, resolution: int = 64, fast_render: bool = True):
        self.resolution = int(resolution)
        self.action_low = -np.ones(5)
        self.action_high = np.ones(5)
        self._gym_env = gymnasium.make(
            "cube-single-v0", ob_type="pixels", visualize_info=False, mode="data_collection",
            width=self.resolution, height=self.resolution, disable_env_checker=True,
        )
        env = self._env = self._gym_env.unwrapped
        # Build the scene with the pixel variant's materials, then switch the environment's own
        # observation to the cheap state vector: frames come from our renderer, on demand.
        env._mjcf_model = env.build_mjcf_model()
        env._ob_type = "states"
        env.reset(seed=0)
        self._model, self._data, self._state_spec = env.model, env.data, STATE_SPEC
        _check_layout(self._model)
        self.state_dim = STATE_DIM
        self._renderer = mujoco_gl.FrameRenderer(self._model, self.resolution, CAMERA, fast=fast_render)
        self._sync()

    def _sync(self) -> None:
        """Bring every derived quantity (poses, contact forces) up to date with the state.

        The next step reads the gripper pose and the frame reads body poses; recomputing them from the
        state after every change makes a restored state indistinguishable from the original.
        """
        mujoco.mj_forward(self._model, self._data)
        mujoco.mj_rnePostConstraint(self._model, self._data)

    # --- simulator state -------------------------------------------------------------------
    def reset(self, seed: int) -> np.ndarray:
        """OGBench's data-collection start: random arm pose, cube pose and goal, all from ``seed``."""
        self._env.reset(seed=int(seed))
        self._sync()
        return self.get_state()

    def step(self, raw_action: np.ndarray) -> np.ndarray:
        action = check_action(self.name, raw_action, self.action_low, self.action_high)
        self._env.step(action)
        self._sync()
        return self.get_state()

    # --- task --------------------------------------------------------------------------------
    def task_state_batch(self, states: np.ndarray) -> np.ndarray:
        """``task_state`` of every row of (N, state_dim) at once."""
        return check_states(self.name, states, self.state_dim)[:, CUBE_XYZ].copy()

    def task_state(self, state: np.ndarray) -> np.ndarray:
        """The cube position (x, y, z) in metres."""
        return check_state(self.name, state, self.state_dim)[CUBE_XYZ].copy()

    def success(self, state: np.ndarray, goal_state: np.ndarray) -> bool:
        return self.task_cost(state, goal_state) <= SUCCESS_DISTANCE

    def task_cost(self, state: np.ndarray, goal_state: np.ndarray) -> float:
        """Distance in metres between the cube positions of ``state`` and ``goal_state``."""
        return float(np.linalg.norm(self.task_state(state) - self.task_state(goal_state)))

    def goal_xyz(self, state: np.ndarray) -> np.ndarray:
        """The episode's goal position for the cube (OGBench's mocap target) stored in ``state``."""
        return check_state(self.name, state, self.state_dim)[GOAL_XYZ].copy()

    def with_cube(self, state: np.ndarray, xyz, quat=(1.0, 0.0, 0.0, 0.0)) -> np.ndarray:
        """A copy of ``state`` with the cube moved to ``xyz`` (orientation ``quat``, wxyz) and at rest."""
        out = check_state(self.name, state, self.state_dim).copy()
        out[CUBE_XYZ] = np.asarray(xyz, dtype=np.float64)
        q = np.asarray(quat, dtype=np.float64)
        out[CUBE_QUAT] = q / np.linalg.norm(q)
        out[CUBE_VEL] = 0.0
        return check_state(self.name, out, self.state_dim)

    def with_goal(self, state: np.ndarray, xyz) -> np.ndarray:
        """A copy of ``state`` whose episode goal (mocap target) is ``xyz``; physics and frames are unaffected."""
        out = check_state(self.name, state, self.state_dim).copy()
        out[GOAL_XYZ] = np.asarray(xyz, dtype=np.float64)
        return check_state(self.name, out, self.state_dim)

    def oracle_info(self, state: np.ndarray) -> dict:
        """OGBench's info dictionary for ``state`` (gripper pose, contact, cube and target poses).

        OGBench's scripted oracles read this; the simulator's current state is left unchanged.
        """
        state = check_state(self.name, state, self.state_dim)
        current = self.get_state()
        if np.array_equal(state, current):
            return self._env.compute_ob_info()
        try:
            self.set_state(state)
            return self._env.compute_ob_info()
        finally:
            self.set_state(current)

    @property
    def ogbench_env(self):
        """The unwrapped OGBench environment (its bounds and helpers); step through this task, not it."""
        return self._env

    def close(self) -> None:
        super().close()
        self._gym_env.close()
