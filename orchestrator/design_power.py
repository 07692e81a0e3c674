"""What a sweep's primary tests can detect, stated before it runs (``orchestrator sweep --dry-run``).

The unit of the primary test is the training seed (``orchestrator.stats``): per task, each primary endpoint
of each arm against the baseline is one paired t on the per-seed means, and Holm's correction runs over
those tests. Before any number exists, the smallest detectable effect can only be given in standardised
units, d_z = mean per-seed difference / std of the per-seed differences; the report turns it into the
metric's own units with the observed std.
"""

from __future__ import annotations

from orchestrator.stats import min_detectable_effect
from orchestrator.sweep_schema import Sweep, objectives


def family_size(sweep: Sweep) -> int:
    """Tests in one task's Holm family: primary endpoints x arms other than the baseline."""
    arms = sum(len(objectives(v, grid)) for v, grid in sweep.variants.items())
    baseline_arms = len(objectives(sweep.baseline, sweep.variants.get(sweep.baseline)))
    return len(sweep.analysis.primary) * max(0, arms - baseline_arms)


def power_lines(sweep: Sweep) -> list[str]:
    """The dry-run's statement of the design's power: endpoints, family, and the minimum detectable d_z."""
    a, seeds, m = sweep.analysis, len(sweep.train.seeds), family_size(sweep)
    head = (f"{sweep.name}: primary endpoints {', '.join(a.primary)}; Holm over {m} test{'s' * (m != 1)} per task "
            f"({len(a.primary)} endpoint{'s' * (len(a.primary) != 1)} x {m // max(1, len(a.primary))} arm"
            f"{'s' * (m // max(1, len(a.primary)) != 1)} against {sweep.baseline})")
    if m == 0:
        return [head + ": no arm to compare with the baseline"]
    if seeds < 2:
        return [head, f"  1 training seed: the primary tests cover evaluation variation only (success: exact McNemar "
                      "on the same episodes); no across-seed effect size can be stated; use 3 or more seeds for a claim"]
    first = min_detectable_effect(seeds, a.alpha / m, a.power)
    alone = min_detectable_effect(seeds, a.alpha, a.power)
    return [head, f"  {seeds} training seeds: a paired t across seeds detects with {a.power:.0%} power a standardised "
                  f"effect d_z >= {first:.2f} at Holm's first step (alpha {a.alpha / m:.3g}), {alone:.2f} alone "
                  f"(alpha {a.alpha:g}); d_z = mean per-seed difference / its std across seeds"]
