"""Parameter counts per part and per preset (``python -m dalewm.model.parameters`` prints the table)."""

from __future__ import annotations

import torch

from dalewm.model.config import PRESETS, ModelConfig
from dalewm.model.objective import VARIANTS, Objective
from dalewm.model.world_model import BACKBONE_PARTS, LeWorldModel


def parameter_counts(cfg: ModelConfig, raw_action_dim: int = 2, objective: Objective | None = None) -> dict[str, int]:
    """Parameters per part, per head and in total (built on the meta device: no memory, no init cost).

    ``objective`` picks the heads (default: all four, as in all_heads).
    """
    with torch.device("meta"):
        model = LeWorldModel(cfg, raw_action_dim, objective or VARIANTS["all_heads"])
    counts = {part: sum(p.numel() for p in getattr(model, part).parameters()) for part in BACKBONE_PARTS}
    counts["backbone"] = sum(counts[p] for p in BACKBONE_PARTS)
    for name, head in model.heads.items():
        counts[f"head_{name}"] = sum(p.numel() for p in head.parameters())
    counts["total"] = sum(p.numel() for p in model.parameters())
    return counts


def parameter_table(raw_action_dim: int = 2) -> str:
    """A Markdown table: parts of every preset, and the total of each variant."""
    counts = {p: parameter_counts(cfg, raw_action_dim) for p, cfg in PRESETS.items()}
    rows = [("encoder (ViT)", "encoder"), ("projector", "projector"), ("action encoder", "action_encoder"),
            ("predictor", "predictor"), ("predictor output projector", "pred_projector"),
            ("backbone (planning path)", "backbone"), ("inverse head", "head_inverse"),
            ("goal-action head", "head_goal"), ("reward head", "head_reward"), ("value head", "head_value")]
    lines = [f"| part ({raw_action_dim}-D raw actions) | " + " | ".join(PRESETS) + " |",
             "|---|" + "---:|" * len(PRESETS)]
    lines += [f"| {label} | " + " | ".join(f"{counts[p][key]:,}" for p in PRESETS) + " |" for label, key in rows]
    for variant, objective in VARIANTS.items():
        totals = [parameter_counts(cfg, raw_action_dim, objective)["total"] for cfg in PRESETS.values()]
        lines.append(f"| total, {variant} | " + " | ".join(f"{t:,}" for t in totals) + " |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(parameter_table())
