"""Model presets (sizes and their optimiser settings) and the five training variants with their weights.

``paper`` is the configuration of the paper's appendix A (LeWM's backbone); ``small`` is sized for CPU
experiments at 64 px and ``tiny`` for tests at 32 px. A variant fixes which auxiliary heads exist and
their default loss weights; ``alpha``, ``beta`` and ``lambda_sig`` can be overridden (the sweeps do).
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

HEAD_NAMES: tuple[str, ...] = ("inverse", "goal", "reward", "value")


@dataclass(frozen=True)
class LossWeights:
    """The objective: loss_pred + lambda_sig SIGReg + alpha inverse + beta goal + reward + value terms."""

    lambda_sig: float
    alpha: float = 0.0    # inverse-dynamics head
    beta: float = 0.0     # goal-action head
    reward: float = 0.0   # legacy reward proxy head (all_heads only)
    value: float = 0.0    # legacy value proxy head (all_heads only)

    def head(self, name: str) -> float:
        return {"inverse": self.alpha, "goal": self.beta, "reward": self.reward, "value": self.value}[name]

    def active_heads(self) -> tuple[str, ...]:
        """The heads that are built and trained: those with a positive weight."""
        return tuple(h for h in HEAD_NAMES if self.head(h) > 0)

    def to_dict(self) -> dict:
        return asdict(self)


# The SPEC table. Which heads a variant may have is fixed by its name; the numbers are defaults.
VARIANTS: dict[str, LossWeights] = {
    "lewm": LossWeights(lambda_sig=0.09),
    "no_sigreg": LossWeights(lambda_sig=0.0),
    "inverse_only": LossWeights(lambda_sig=0.09, alpha=0.1),
    "all_heads": LossWeights(lambda_sig=0.09, alpha=0.1, beta=0.1, reward=0.05, value=0.01),
    "dalewm": LossWeights(lambda_sig=0.09, alpha=0.1, beta=0.1),
}


def model_config(preset: str, where: str = "train config") -> ModelConfig:
    if preset not in PRESETS:
        raise InputError(where, "preset", f"unknown preset {preset!r}; known: {', '.join(PRESETS)}")
    return PRESETS[preset]


def resolve_weights(variant: str, alpha: float | None = None, beta: float | None = None,
                    lambda_sig: float | None = None, where: str = "train config") -> LossWeights:
    """The variant's weights with overrides applied; an override the variant cannot honour is an error.

    ``alpha`` needs a variant with an inverse head, ``beta`` one with a goal-action head, and
    ``no_sigreg`` keeps lambda_sig = 0 (a positive value would make it another variant).
    """
    if variant not in VARIANTS:
        raise InputError(where, "variant", f"unknown variant {variant!r}; known: {', '.join(VARIANTS)}")
    base = VARIANTS[variant]
    for name, value in (("alpha", alpha), ("beta", beta), ("lambda_sig", lambda_sig)):
        if value is not None and not (float(value) >= 0.0 and float(value) < float("inf")):
            raise InputError(where, name, f"must be a finite number >= 0, got {value}")
    if alpha is not None and base.alpha == 0 and alpha > 0:
        raise InputError(where, "alpha", f"variant {variant} has no inverse head")
    if beta is not None and base.beta == 0 and beta > 0:
        raise InputError(where, "beta", f"variant {variant} has no goal-action head")
    if lambda_sig is not None and variant == "no_sigreg" and lambda_sig > 0:
        raise InputError(where, "lambda_sig", "variant no_sigreg has no SIGReg term")
    return LossWeights(
        lambda_sig=base.lambda_sig if lambda_sig is None else float(lambda_sig),
        alpha=base.alpha if alpha is None else float(alpha),
        beta=base.beta if beta is None else float(beta),
        reward=base.reward, value=base.value,
    )
