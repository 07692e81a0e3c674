"""The ceiling of the paper's state probe: its definition fitted on a perfect single-frame encoder.

    python tools/paper_state_probe_ceiling.py --dataset D [--format json]

Why: the paper's state probe regresses the raw task state and averages R^2 uniformly over its outputs.
On PushT that state holds the agent's velocity (not in one frame) and the block's unwrapped angle (it
accumulates turns), so even a perfect encoder of one frame scores far below 1, and a model's value
is read against this ceiling, not against 1. This fits that probe (the diagnostics' ridge, split and
transitions, split seed 0, diagnostic seed 0) on the latent of a perfect single-frame encoder (the state
outputs one frame determines: ``dalewm.diagnostics.probe_targets``) and prints R^2 per raw output and
their mean. The diagnostics' own state probe now predicts the outputs a frame can hold (angles as cos,
sin) and reports this kind of ceiling beside every model.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from dalewm.data.dataset import open_dataset, split_episodes
from dalewm.diagnostics.config import DiagnosticsConfig
from dalewm.diagnostics.probe_targets import state_targets
from dalewm.diagnostics.probes import probe_split
from dalewm.diagnostics.ridge import fit_ridge, r2_per_output
from dalewm.diagnostics.runner import PROBE_GOAL_OFFSET, held_out_episodes
from dalewm.diagnostics.transitions import held_out_transitions


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--dataset", required=True)
    p.add_argument("--format", choices=["table", "json"], default="table")
    args = p.parse_args()
    ds = open_dataset(args.dataset)
    cfg = DiagnosticsConfig()
    norm = ds.norm_stats(split_episodes(ds.num_episodes, seed=0).train)
    tr = held_out_transitions(ds, held_out_episodes(ds), norm, seed=cfg.seed, max_count=cfg.probe_max_transitions,
                              goal_offset=PROBE_GOAL_OFFSET)
    z = state_targets(ds.task, ds.task_state.shape[1]).single_frame_features(tr.task_state)
    test = np.isin(tr.episode, probe_split(tr.episode, cfg.seed, cfg.probe_test_fraction))
    fit = fit_ridge(z[~test], tr.task_state[~test], cfg.probe_l2)
    r2 = r2_per_output(tr.task_state[test], fit.predict(z[test]))
    out = {"task": ds.task, "transitions": int(len(tr)), "test_transitions": int(test.sum()),
           "r2_per_raw_output": [round(float(v), 4) for v in r2], "r2_mean": round(float(r2.mean()), 4)}
    if args.format == "json":
        print(json.dumps(out))
    else:
        print(f"{ds.task}: the paper's state probe on a perfect single-frame encoder, {out['test_transitions']} "
              f"test transitions of {out['transitions']}")
        print("R^2 per raw task-state output:", " ".join(f"{v:+.3f}" for v in r2), f"; mean {r2.mean():+.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
