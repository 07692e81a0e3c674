"""What the MuJoCo tasks share: the full state through mj_getState / mj_setState, and frames.

A subclass sets ``_model``, ``_data``, ``_state_spec`` (the mjtState bits its future depends on),
``state_dim`` and ``_renderer`` (a mujoco_gl.FrameRenderer), and implements ``_sync`` (recompute the
derived quantities after a state change, so a restored state steps and renders like the original).
"""

from __future__ import annotations

from dalewm.envs import mujoco_gl  # noqa: I001 - sets MUJOCO_GL before MuJoCo is imported

import mujoco
import numpy as np

from dalewm.envs.base import check_state


class MujocoTask:
    name: str
    state_dim: int

    def _sync(self) -> None:
        raise TypeError(f"{type(self).__name__} must define _sync()")

    def get_state(self) -> np.ndarray:
        state = np.empty(self.state_dim, dtype=np.float64)
        mujoco.mj_getState(self._model, self._data, state, self._state_spec)
        return state

    def set_state(self, state: np.ndarray) -> None:
        state = check_state(self.name, state, self.state_dim)
        mujoco.mj_setState(self._model, self._data, state, self._state_spec)
        self._sync()

    def render(self) -> np.ndarray:
        return self._renderer.render(self._data)

    def render_state(self, state: np.ndarray) -> np.ndarray:
        """The frame of ``state``; MuJoCo draws only its current state, so it is set and restored."""
        state = check_state(self.name, state, self.state_dim)
        saved = self.get_state()
        try:
            self.set_state(state)
            return self.render()
        finally:
            self.set_state(saved)

    def close(self) -> None:
        self._renderer.close()

    def __del__(self):
        renderer = getattr(self, "_renderer", None)
        if renderer is not None:
            renderer.close()


__all__ = ["MujocoTask", "mujoco_gl"]
