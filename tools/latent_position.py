"""Does a TwoRoom checkpoint's latent know where the agent is? Position probes and a patch-alias check.

    python tools/latent_position.py --checkpoint CKPT --dataset D [--format json]

Why: TwoRoom's frames differ only by the agent, a dot a few pixels wide, so a latent that plans well
must be a smooth function of the agent's position. This prints, on frames of the checkpoint's
training and held-out episodes (split seed 0):

* the latent's spread: per-dimension std and the participation ratio of its covariance spectrum;
* position probes: an affine ridge fit (l2 1e-4) and a 10-nearest-neighbour regression from z to the
  agent's (x, y), R^2 on held-out frames (a nonlinear probe too: a latent can hold the position in a
  form no linear map reads);
* distance alignment: Spearman between ||z_i - z_j|| and ||s_i - s_j|| over 3,000 random held-out
  frame pairs (all pairs, and pairs closer than 40 px);
* the patch-alias check: the mean latent distance when the agent is moved along x by fractions of
  one ViT patch (28 world px at 64 px and patch 8), from 40 random starts in the left room. A latent
  that encodes where the agent sits inside its patch rather than where it is returns close to its
  start after a whole patch.
"""

from __future__ import annotations

import argparse
import json

import dalewm  # noqa: F401  - chooses the matmul path (dalewm/numerics.py) before torch loads
import numpy as np
import torch
from scipy.stats import spearmanr

from dalewm.data.dataset import open_dataset, split_episodes
from dalewm.envs import make
from dalewm.model.checkpoint import load_checkpoint
from dalewm.observations import Observations

SHIFT_PATCHES = (0.125, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 3.0)


def _rows(ds, episodes, k, rng) -> np.ndarray:
    rows = np.concatenate([np.arange(ds.episode_offset[e], ds.episode_offset[e] + ds.episode_length[e])
                           for e in episodes])
    return np.sort(rng.choice(rows, size=min(k, len(rows)), replace=False))


def _ridge_r2(xtr, ytr, xte, yte, l2=1e-4) -> float:
    a = np.c_[xtr, np.ones(len(xtr))]
    w = np.linalg.solve(a.T @ a + l2 * np.eye(a.shape[1]), a.T @ ytr)
    pred = np.c_[xte, np.ones(len(xte))] @ w
    return float(1 - ((pred - yte) ** 2).sum() / ((yte - yte.mean(0)) ** 2).sum())


def _knn_r2(xtr, ytr, xte, yte, k=10) -> float:
    d = ((xte[:, None] - xtr[None]) ** 2).sum(-1)
    pred = ytr[np.argsort(d, 1)[:, :k]].mean(1)
    return float(1 - ((pred - yte) ** 2).sum() / ((yte - yte.mean(0)) ** 2).sum())


def measure(checkpoint: str, dataset: str) -> dict:
    ckpt = load_checkpoint(checkpoint)
    wm = ckpt.world_model("cpu")
    ds = open_dataset(dataset)
    if ds.task != "tworoom":
        raise SystemExit(f"latent_position: {dataset} is a {ds.task} dataset; this check is for TwoRoom")
    split = split_episodes(ds.num_episodes, seed=0)
    rng = np.random.default_rng(0)
    tr, te = _rows(ds, split.train, 4000, rng), _rows(ds, split.val, 2000, rng)

    def encode(pixels, states):
        with torch.no_grad():
            return wm.encode(Observations(pixels, np.asarray(states, dtype=np.float64))).double().numpy()

    ztr, zte = encode(ds.frames(tr), ds.state[tr]), encode(ds.frames(te), ds.state[te])
    s_tr, s_te = ds.task_state[tr], ds.task_state[te]
    ev = np.sort(np.linalg.eigvalsh(np.cov(ztr.T)))[::-1]
    i, j = rng.integers(0, len(te), 3000), rng.integers(0, len(te), 3000)
    dz = np.linalg.norm(zte[i] - zte[j], axis=1)
    dstate = np.linalg.norm(s_te[i] - s_te[j], axis=1)
    near = dstate < 40

    task = make("tworoom", resolution=ds.resolution)
    patch = 224.0 / ds.resolution * ckpt.model_config.patch_size
    starts = np.stack([rng.uniform(20, 80, 40), rng.uniform(20, 200, 40)], 1)
    z0 = encode(np.stack([task.render_state(s) for s in starts]), starts)
    alias = {}
    for f in SHIFT_PATCHES:
        moved = starts + [f * patch, 0.0]
        z = encode(np.stack([task.render_state(s) for s in moved]), moved)
        alias[f] = float(np.linalg.norm(z - z0, axis=1).mean())
    task.close()
    return {
        "checkpoint": checkpoint, "latent_std_mean": float(ztr.std(0).mean()), "latent_std_min": float(ztr.std(0).min()),
        "participation_ratio": float(ev.sum() ** 2 / (ev ** 2).sum()),
        "position_probe_r2_linear": _ridge_r2(ztr, s_tr, zte, s_te), "position_probe_r2_knn": _knn_r2(ztr, s_tr, zte, s_te),
        "distance_spearman_all": float(spearmanr(dz, dstate)[0]),
        "distance_spearman_near": float(spearmanr(dz[near], dstate[near])[0]),
        "patch_world_px": patch, "latent_distance_by_shift_in_patches": alias,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--dataset", required=True, help="a TwoRoom dataset (the checkpoint's)")
    p.add_argument("--format", choices=["table", "json"], default="table")
    args = p.parse_args()
    out = measure(args.checkpoint, args.dataset)
    if args.format == "json":
        print(json.dumps(out, indent=1))
        return
    for k, v in out.items():
        if k == "latent_distance_by_shift_in_patches":
            print(f"latent distance after moving the agent by a fraction of a patch ({out['patch_world_px']:.0f} px):")
            for f, d in v.items():
                print(f"  {f:5.3f} patch: {d:.3f}")
        elif k != "patch_world_px":
            print(f"{k}: {v:.3f}" if isinstance(v, float) else f"{k}: {v}")


if __name__ == "__main__":
    main()
