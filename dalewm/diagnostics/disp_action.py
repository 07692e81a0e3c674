"""The geometric signature of inverse-action training (paper Claim 1, appendix B).

Global Spearman (average ranks) of the latent displacement ||z_t+5 - z_t|| (encoder latents of frames
5 raw steps apart) against the action magnitude ||a_t|| (the norm of the z-scored 5-action block
between them, the action as the model sees it) over held-out transitions (the paper: 38,400 PushT
transitions; here all held-out transitions up to a cap).
"""

from __future__ import annotations

import numpy as np

from dalewm.diagnostics.ranks import spearman
from dalewm.diagnostics.transitions import Transitions
from dalewm.results import StageResult


def disp_action_result(tr: Transitions, z: np.ndarray, z_next: np.ndarray) -> StageResult:
    dz = np.linalg.norm(np.asarray(z_next, np.float64) - np.asarray(z, np.float64), axis=-1)
    da = np.linalg.norm(tr.block, axis=-1)
    rho = float(spearman(dz, da))
    out = StageResult("disp_action_spearman")
    out.add_array("episode", ("transition",), tr.episode)
    out.add_array("step", ("transition",), tr.step)
    out.add_array("latent_displacement", ("transition",), dz)
    out.add_array("action_norm", ("transition",), da)
    out.add_metric("disp_action_spearman", rho, len(tr) if np.isfinite(rho) else 0)
    return out
