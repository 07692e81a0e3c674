"""Headless MuJoCo rendering: a fresh process, both tasks in one process, speed settings, errors."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from dalewm.envs import mujoco_gl
from dalewm.envs.reacher import Reacher

REPO = Path(__file__).resolve().parents[3]

_BOTH_TASKS = textwrap.dedent(
    """
    import gc, os
    import numpy as np
    from dalewm.envs import make
    reacher = make("reacher", resolution=64)
    assert os.environ["MUJOCO_GL"] == "egl", os.environ.get("MUJOCO_GL")  # set by dalewm.envs.mujoco_gl
    cube = make("cube", resolution=64)
    frames = [reacher.render(), cube.render()]
    reacher.step(np.ones(2))
    cube.step(np.array([1.0, 0.0, 0.0, 0.0, 0.0]))
    frames += [reacher.render(), cube.render()]
    for f in frames:
        assert f.shape == (64, 64, 3) and f.dtype == np.uint8 and f.std() > 0
    assert not np.array_equal(frames[0], frames[2]) and not np.array_equal(frames[1], frames[3])
    spare = make("reacher", resolution=32)
    spare.render()
    del spare  # closed by garbage collection
    gc.collect()
    reacher.close()
    reacher.close()  # closing twice is harmless
    print("RENDERED", flush=True)
    # `cube` is left open: its renderer must be freed at interpreter exit without a traceback.
    """
)


def test_fresh_process_renders_reacher_and_cube_and_exits_cleanly():
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
    proc = subprocess.run([sys.executable, "-c", _BOTH_TASKS], cwd=REPO, env=env, capture_output=True,
                          text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr
    assert "RENDERED" in proc.stdout
    for marker in ("Traceback", "Exception ignored", "EGL_BAD", "Error"):
        assert marker not in proc.stderr, proc.stderr


def test_importing_mujoco_first_without_mujoco_gl_gives_a_clear_error():
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "DISPLAY")}
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
    script = "import mujoco\nfrom dalewm.envs.reacher import Reacher\nReacher(resolution=32).render()\n"
    proc = subprocess.run([sys.executable, "-c", script], cwd=REPO, env=env, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode != 0
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("RuntimeError") and "set MUJOCO_GL=egl" in last and "libegl1" in last, proc.stderr


def test_fast_settings_turn_off_shadows_reflections_and_multisampling():
    fast, default = Reacher(resolution=64), Reacher(resolution=64, fast_render=False)
    try:
        assert not np.array_equal(fast.render(), default.render())
        flags = mujoco_gl.mujoco.mjtRndFlag
        for task, expected in ((fast, 0), (default, 1)):
            scene = task._renderer._renderer.scene
            assert scene.flags[flags.mjRND_SHADOW] == expected
            assert scene.flags[flags.mjRND_REFLECTION] == expected
        assert fast._model.vis.quality.offsamples == 0
        assert default._model.vis.quality.offsamples > 0
    finally:
        fast.close()
        default.close()


def test_missing_egl_names_the_debian_packages(monkeypatch):
    def no_gl(*args, **kwargs):
        raise ImportError("Cannot initialize a EGL device display.")

    monkeypatch.setattr(mujoco_gl.mujoco, "Renderer", no_gl)
    monkeypatch.setenv("MUJOCO_GL", "egl")
    task = Reacher(resolution=32)
    try:
        with pytest.raises(RuntimeError) as err:
            task.render()
        for package in ("libegl1", "libegl-mesa0", "libgl1-mesa-dri", "libopengl0"):
            assert package in str(err.value)
    finally:
        task.close()


def test_unknown_camera_is_a_value_error():
    task = Reacher(resolution=32)
    try:
        with pytest.raises(ValueError):
            mujoco_gl.FrameRenderer(task._model, 32, "no_such_camera")
    finally:
        task.close()


def test_a_closed_task_renders_again_on_demand():
    task = Reacher(resolution=32)
    first = task.render()
    task.close()
    np.testing.assert_array_equal(task.render(), first)
    task.close()
