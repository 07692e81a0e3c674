"""Model presets: the sizes of the world model and the optimiser settings that go with them.

``paper`` is the configuration of the paper's appendix A (LeWM's backbone); ``small`` is sized for CPU
experiments at 64 px and ``tiny`` for tests at 32 px. What a model is trained for (its variant and loss
weights) is ``dalewm.model.objective.Objective``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

from dalewm.errors import InputError


@dataclass(frozen=True)
class ModelConfig:
    """Sizes of every part of the world model, and the optimiser settings that go with the preset."""

    resolution: int           # input frames are resolution x resolution RGB
    patch_size: int
    vit_width: int
    vit_depth: int
    vit_heads: int
    vit_mlp_ratio: int        # ViT MLP hidden = ratio x width
    latent_dim: int           # z (the projector's output and the predictor's model width)
    projector_hidden: int     # projector and predictor output projector: D -> hidden -> D (BatchNorm1d)
    predictor_depth: int
    predictor_heads: int
    predictor_head_dim: int   # attention inner width = heads x head_dim
    predictor_mlp: int
    predictor_dropout: float
    history: int              # frames the predictor sees (learned position embedding of this length)
    action_hidden: int        # action encoder: block_dim -> action_hidden -> latent_dim
    head_hidden: int          # auxiliary heads: 2 hidden layers of this width
    lr: float
    batch_size: int
    weight_decay: float
    warmup_fraction: float    # linear warm-up over this fraction of the schedule, then cosine to 0
    grad_clip: float
    pos_init: str = "trunc_normal"  # ViT position-embedding start: trunc_normal (LeWM) | sincos (dalewm.model.vit)

    def __post_init__(self):
        if self.resolution % self.patch_size:
            raise ValueError(f"resolution {self.resolution} is not a multiple of patch size {self.patch_size}")
        if self.vit_width % self.vit_heads:
            raise ValueError(f"ViT width {self.vit_width} is not divisible by {self.vit_heads} heads")

    def to_dict(self) -> dict:
        return asdict(self)

    @staticmethod
    def from_dict(d: dict) -> "ModelConfig":
        names = {f.name for f in fields(ModelConfig)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown model configuration field(s): {', '.join(sorted(unknown))}")
        return ModelConfig(**d)


PRESETS: dict[str, ModelConfig] = {
    # Appendix A: ViT-Tiny/14 at 224 px, projector 192-2048-192, predictor 6 x (16 x 64), MLP 2048,
    # dropout 0.1, 3-frame history; action encoder 5*raw -> 768 -> 192; training table of the paper.
    "paper": ModelConfig(
        resolution=224, patch_size=14, vit_width=192, vit_depth=12, vit_heads=3, vit_mlp_ratio=4,
        latent_dim=192, projector_hidden=2048, predictor_depth=6, predictor_heads=16, predictor_head_dim=64,
        predictor_mlp=2048, predictor_dropout=0.1, history=3, action_hidden=768, head_hidden=256,
        lr=5e-5, batch_size=128, weight_decay=1e-3, warmup_fraction=0.01, grad_clip=1.0,
    ),
    # CPU experiments at 64 px: the ViT 96 x 4 of SPEC section 6 (lr 1e-3, batch 64) with a predictor
    # and projectors scaled down by the same factor, so that the encoder stays the dominant cost. The
    # position embedding starts as a 2-D sine-cosine table: with LeWM's std-0.02 start, a CPU-length
    # LeWM encoded where the agent sits inside its patch, not where it is (dalewm/model/vit.py).
    "small": ModelConfig(
        resolution=64, patch_size=8, vit_width=96, vit_depth=4, vit_heads=3, vit_mlp_ratio=4,
        latent_dim=96, projector_hidden=512, predictor_depth=3, predictor_heads=4, predictor_head_dim=32,
        predictor_mlp=384, predictor_dropout=0.1, history=3, action_hidden=384, head_hidden=256,
        lr=1e-3, batch_size=64, weight_decay=1e-3, warmup_fraction=0.02, grad_clip=1.0, pos_init="sincos",
    ),
    # Tests at 32 px: seconds per epoch on a tiny dataset.
    "tiny": ModelConfig(
        resolution=32, patch_size=8, vit_width=32, vit_depth=2, vit_heads=2, vit_mlp_ratio=2,
        latent_dim=32, projector_hidden=64, predictor_depth=2, predictor_heads=2, predictor_head_dim=16,
        predictor_mlp=64, predictor_dropout=0.1, history=3, action_hidden=64, head_hidden=32,
        lr=2e-3, batch_size=32, weight_decay=1e-3, warmup_fraction=0.05, grad_clip=1.0, pos_init="sincos",
    ),
}


def model_config(preset: str, where: str = "train config") -> ModelConfig:
    if preset not in PRESETS:
        raise InputError(where, "preset", f"unknown preset {preset!r}; known: {', '.join(PRESETS)}")
    return PRESETS[preset]
