"""LeWM / DA-LeWM as one nn.Module: encoder + projector, action encoder, predictor + output projector,
the variant's auxiliary heads, and the training objective.

Objective (teacher forcing, end to end, no stop-gradient, as LeWM): with z_k the projected encoder
latents of the 4 clip frames and a_k the action blocks, the predictor reads z_0..z_2 with a_0..a_2 and
its output k is compared with z_{k+1}: loss_pred = MSE. loss_total = loss_pred + lambda_sig SIGReg(z_0..z_3)
+ alpha loss_inverse + beta loss_goal + w_r loss_reward + w_v loss_value, each term only when its weight
is positive. Planning uses the encoder and predictor only (``encode_pixels``, ``rollout``).
"""

from __future__ import annotations

import hashlib

import torch
import torch.nn.functional as F
from torch import nn

from dalewm.model.config import ModelConfig
from dalewm.model.heads import build_head, head_loss
from dalewm.model.objective import HEAD_NAMES, Objective
from dalewm.model.pixels import to_encoder_input
from dalewm.model.predictor import ActionEncoder, Predictor
from dalewm.model.projector import Projector
from dalewm.model.seeding import stream_seed
from dalewm.model.sigreg import SIGReg
from dalewm.model.vit import ViTEncoder

FRAMESKIP = 5
BACKBONE_PARTS = ("encoder", "projector", "action_encoder", "predictor", "pred_projector")


class LeWorldModel(nn.Module):
    def __init__(self, cfg: ModelConfig, raw_action_dim: int, objective: Objective, seed: int = 0,
                 frameskip: int = FRAMESKIP):
        super().__init__()
        if raw_action_dim < 1:
            raise ValueError(f"raw action dim must be positive, got {raw_action_dim}")
        self.cfg, self.objective, self.seed = cfg, objective, int(seed)
        self.raw_action_dim, self.frameskip = int(raw_action_dim), int(frameskip)
        self.block_dim = self.frameskip * self.raw_action_dim
        self.latent_dim = cfg.latent_dim
        d = cfg.latent_dim
        # The backbone is built from its own seeded stream: identical for every variant of one seed.
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(stream_seed(seed, "backbone"))
            self.encoder = ViTEncoder(cfg.resolution, cfg.patch_size, cfg.vit_width, cfg.vit_depth, cfg.vit_heads,
                                      cfg.vit_mlp_ratio, cfg.pos_init)
            self.projector = Projector(cfg.vit_width, cfg.projector_hidden, d)
            self.action_encoder = ActionEncoder(self.block_dim, cfg.action_hidden, d)
            self.predictor = Predictor(d, cfg.predictor_depth, cfg.predictor_heads, cfg.predictor_head_dim,
                                       cfg.predictor_mlp, cfg.predictor_dropout, cfg.history)
            self.pred_projector = Projector(d, cfg.projector_hidden, d)
        self.heads = nn.ModuleDict()
        for name in objective.active_heads():
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(stream_seed(seed, f"head/{name}"))
                self.heads[name] = build_head(name, d, self.block_dim, cfg.head_hidden)

    # -- planning path -------------------------------------------------------------------------------
    @property
    def device(self) -> torch.device:
        return self.encoder.pos_embed.device

    def encode_pixels(self, pixels: torch.Tensor) -> torch.Tensor:
        """uint8 frames (..., R, R, 3) -> latents (..., D)."""
        x = to_encoder_input(pixels, self.device)
        lead = x.shape[:-3]
        z = self.projector(self.encoder(x.reshape(-1, *x.shape[-3:])))
        return z.reshape(*lead, -1)

    def predict(self, z: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Latents (N, T, D) and action blocks (N, T, block_dim) -> predicted next latents (N, T, D)."""
        return self.pred_projector(self.predictor(z, self.action_encoder(actions)))

    def rollout(self, z0: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Autoregressive rollout from start latents (N, D) under action blocks (N, H, block_dim) -> (N, H, D).

        Step h feeds the predictor the last ``history`` latents (the start and earlier predictions) with
        their action blocks, at window positions 0..T-1, and keeps the last output: the same numbers as
        ``predict(window, blocks)[:, -1]`` per step (``rollout_reference``), computed with less work.
        The action embeddings and AdaLN modulations depend on the actions only and are computed once;
        while the window still grows from position 0, the earlier tokens' features are unchanged
        (causal attention), so only the new token is run, against cached keys and values; once it
        slides, every position changes and the window is re-run, its last block for the last token
        only. Outputs agree with the reference to float rounding (tests/dalewm/model).
        """
        self._check_rollout_input(z0, actions)
        mods = self.predictor.modulations(self.action_encoder(actions))
        hist = self.cfg.history
        window, out, cache = [z0], [], None
        for h in range(actions.shape[1]):
            if h < hist:
                feats, cache = self.predictor.extend(window[-1], [m[:, h:h + 1] for m in mods], cache)
            else:
                lo = h + 1 - hist
                feats = self.predictor.last(torch.stack(window[lo:], dim=1), [m[:, lo:h + 1] for m in mods])
            z_next = self.pred_projector(feats)
            window.append(z_next)
            out.append(z_next)
        return torch.stack(out, dim=1)

    def rollout_reference(self, z0: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """``rollout`` by its definition: the whole window through ``predict`` at every step."""
        self._check_rollout_input(z0, actions)
        window = [z0]
        out = []
        hist = self.cfg.history
        for h in range(actions.shape[1]):
            lo = max(0, h + 1 - hist)
            z_next = self.predict(torch.stack(window[lo:], dim=1), actions[:, lo:h + 1])[:, -1]
            window.append(z_next)
            out.append(z_next)
        return torch.stack(out, dim=1)

    @staticmethod
    def _check_rollout_input(z0: torch.Tensor, actions: torch.Tensor) -> None:
        if z0.ndim != 2 or actions.ndim != 3 or actions.shape[0] != z0.shape[0]:
            raise ValueError(f"rollout takes z0 (N, D) and actions (N, H, A), got {tuple(z0.shape)}, "
                             f"{tuple(actions.shape)}")

    # -- training objective -------------------------------------------------------------------------------
    def losses(self, batch: dict[str, torch.Tensor], sigreg: SIGReg | None) -> dict[str, torch.Tensor]:
        """The loss terms of one clip batch (pixels (B, F, R, R, 3) uint8, actions (B, F-1, block_dim)...)."""
        z = self.encode_pixels(batch["pixels"])
        actions = batch["actions"]
        ctx = z.shape[1] - 1
        if ctx > self.cfg.history or actions.shape[1] != ctx:
            raise ValueError(f"a clip of {z.shape[1]} frames needs {ctx} action blocks and history >= {ctx}")
        pred = self.predict(z[:, :ctx], actions)
        out = {"loss_pred": F.mse_loss(pred.float(), z[:, 1:].float())}
        total = out["loss_pred"]
        w = self.objective
        if w.lambda_sig > 0:
            if sigreg is None:
                raise ValueError("this variant trains with SIGReg: pass the regulariser")
            out["loss_sigreg"] = sigreg(z.transpose(0, 1))
            total = total + w.lambda_sig * out["loss_sigreg"]
        for name in HEAD_NAMES:
            if name in self.heads:
                out[f"loss_{name}"] = head_loss(name, self.heads[name], z, batch)
                total = total + w.head(name) * out[f"loss_{name}"]
        out["loss_total"] = total
        return out

    def backbone_state_dict(self) -> dict[str, torch.Tensor]:
        """Weights of the planning path (encoder, projectors, action encoder, predictor)."""
        return {k: v for k, v in self.state_dict().items() if k.split(".", 1)[0] in BACKBONE_PARTS}

    def fingerprint(self, backbone_only: bool = True) -> str:
        """Fingerprint of the backbone (or all) weights."""
        return state_fingerprint(self.backbone_state_dict() if backbone_only else self.state_dict())


def state_fingerprint(state: dict[str, torch.Tensor]) -> str:
    """SHA-256 prefix of a state dict: equal fingerprints mean bit-identical weights."""
    h = hashlib.sha256()
    for k in sorted(state):
        h.update(k.encode())
        h.update(state[k].detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:16]
