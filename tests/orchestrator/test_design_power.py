"""What a sweep's primary tests can detect, before it runs: the family size from the sweep's arms and
endpoints, the minimum detectable effect from its seeds, printed by ``orchestrator sweep --dry-run``."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from orchestrator.design_power import family_size, power_lines
from orchestrator.stats import min_detectable_effect
from orchestrator.sweep import load_sweep, parse_sweep

ROOT = Path(__file__).resolve().parents[2]
BASE = {"name": "t", "task": "tworoom", "preset": "tiny", "dataset": {"episodes": 80, "max_steps": 40},
        "variants": {"lewm": {}, "dalewm": {"beta": [0.03, 0.3]}}, "train": {"seeds": [0, 1, 2, 3, 4]},
        "evaluate": {"episodes": 2, "seeds": [0]}, "diagnostics": {"run": []}}


def test_the_family_is_every_primary_endpoint_of_every_arm_against_the_baseline():
    sweep = parse_sweep(BASE, "t.yaml")
    assert family_size(sweep) == 2 * 2          # default endpoints x two dalewm settings
    one = parse_sweep({**BASE, "analysis": {"primary": ["online_success"]}}, "t.yaml")
    assert family_size(one) == 2
    lines = power_lines(sweep)
    assert lines[0] == ("t: primary endpoints online_success, plan_real_spearman; Holm over 4 tests per task "
                        "(2 endpoints x 2 arms against lewm)")
    first, alone = min_detectable_effect(5, 0.05 / 4), min_detectable_effect(5, 0.05)
    assert f"d_z >= {first:.2f} at Holm's first step (alpha 0.0125), {alone:.2f} alone (alpha 0.05)" in lines[1]
    assert first > alone


def test_one_seed_says_it_can_state_no_across_seed_effect():
    lines = power_lines(parse_sweep({**BASE, "train": {"seeds": [0]}}, "t.yaml"))
    assert "1 training seed: the primary tests cover evaluation variation only" in lines[1]
    assert "McNemar" in lines[1]


def test_the_dry_run_states_the_power_of_a_shipped_experiment():
    sweep = load_sweep(ROOT / "sweeps" / "tworoom_cpu.yaml")
    proc = subprocess.run([sys.executable, "-m", "orchestrator.cli", "sweep", "sweeps/tworoom_cpu.yaml", "--dry-run"],
                          cwd=str(ROOT), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stderr.rstrip().endswith("\n".join(power_lines(sweep)))
    assert f"{len(sweep.train.seeds)} training seeds" in proc.stderr
