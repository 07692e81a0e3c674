"""Queries, paired comparisons and the report over a store of StageResults built in the test."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import stats as sst

from dalewm.errors import InputError
from orchestrator.query import (by_real_cost, compare, filter_rows, format_compare, format_rows, has_training_seed,
                                load_rows, parse_where, unit_samples)
from orchestrator.report import shown_comparisons, write_report
from orchestrator.stats import MCNEMAR, ONE_SEED_NOTE, compare_table, holm, per_seed_means, split_key
from tests.orchestrator.synthetic import SWEEP, fill


@pytest.fixture()
def synth(tmp_path):
    return fill(tmp_path / "s")


def test_rows_carry_the_configuration_and_per_seed_success(synth):
    store, graph = synth
    rows = load_rows(store)
    for key in ("sweep", "task", "variant", "alpha", "beta", "train_seed", "epoch", "eval_seed", "metric", "value", "n"):
        assert all(key in r for r in rows)
    success = filter_rows(rows, "online_success")
    assert len(success) == 3 * 3 * 2 * 2 + 3 * 2  # arms x train seeds x epochs x eval seeds + references x eval seeds
    assert {r["variant"] for r in success if r["train_seed"] is None} == {"oracle", "greedy", "random"}
    success = [r for r in success if r["train_seed"] is not None]
    assert {r["eval_seed"] for r in success} == {0, 1} and all(r["n"] == 4 for r in success)
    assert all(0.0 <= r["value"] <= 100.0 for r in success)
    losses = filter_rows(rows, "loss_total", parse_where(["variant=lewm", "train_seed=1"]))
    assert [r["epoch"] for r in losses] == [1, 2]
    assert losses[0]["value"] == pytest.approx(1.0)
    betas = {r["beta"] for r in filter_rows(rows, "plan_real_spearman", parse_where(["variant=dalewm"]))}
    assert betas == {0.03, 0.3}
    assert filter_rows(rows, "plan_real_spearman", parse_where(["beta=0.03", "epoch=2"]))


def test_where_refuses_unknown_keys_and_table_shows_differing_columns(synth):
    store, _ = synth
    with pytest.raises(InputError, match="unknown key"):
        parse_where(["colour=red"])
    with pytest.raises(InputError, match="KEY=VALUE"):
        parse_where(["beta"])
    rows = filter_rows(load_rows(store), "plan_real_spearman", parse_where(["train_seed=0", "epoch=1"]))
    table = format_rows(rows, "table")
    header = table.splitlines()[0].split()
    assert "arm" in header and "beta" in header and "train_seed" not in header and "task" not in header
    assert "same in every row" in table and "task=pusht" in table
    data = json.loads(format_rows(rows, "json"))
    assert len(data) == 3 and all("train_seed" in d for d in data)
    csv = format_rows(rows, "csv").splitlines()
    assert csv[0].startswith("sweep,task,variant") and len(csv) == 4


def test_compare_pairs_units_by_explicit_keys(synth):
    store, _ = synth
    rows = [r for r in compare(store, "lewm", "plan_real_spearman") if r.epoch == 2]
    assert {r.comparison.variant for r in rows} == {"dalewm(beta=0.03)", "dalewm(beta=0.3)"}
    samples = unit_samples(store, "plan_real_spearman")[("synth", "pusht", 2, "plan_real_spearman")]
    expected = compare_table(samples, "lewm", units="pairs")
    unadjusted = ("p_t_holm", "p_wilcoxon_holm", "unit_p_t_holm", "family")  # compare's family is its whole table
    for row, exp in zip(sorted(rows, key=lambda r: r.comparison.variant), sorted(expected, key=lambda c: c.variant)):
        assert {k: v for k, v in row.comparison.to_dict().items() if k not in unadjusted} == \
            {k: v for k, v in exp.to_dict().items() if k not in unadjusted}
        assert row.comparison.n == 3 * 5 and row.comparison.seeds == 3  # training seeds x pairs
    key = next(iter(samples["lewm"]))
    assert dict(key)["start_goal"] == (0, 1, 25)
    success = [r for r in compare(store, "lewm", "online_success") if r.epoch == 1]
    assert all(r.comparison.n == 3 * 2 * 4 for r in success)  # train seeds x eval seeds x episodes


def test_undefined_pairs_are_excluded_and_counted(tmp_path):
    store, _ = fill(tmp_path / "s", undefined_in_lewm=2)
    rows = [r for r in compare(store, "lewm", "plan_real_spearman")]
    assert rows and all(r.comparison.excluded == 3 and r.comparison.n == 12 for r in rows)  # one pair per seed


def test_report_has_tables_with_n_and_p_and_figures(synth, tmp_path):
    store, _ = synth
    path = write_report(store, tmp_path / "report")
    text = path.read_text()
    assert "### Online success (%)" in text and "Plan-Real Spearman (pusht)" in text
    assert "Sensitivity to beta" in text and "p=" in text and "n=" in text
    assert "Online success over epochs (pusht, %)" in text
    pngs = sorted(p.name for p in (tmp_path / "report").glob("*.png"))
    assert pngs == ["synth_learning_curves.png", "synth_training_loss.png"]
    for name in pngs:
        assert f"]({name})" in text
        assert (tmp_path / "report" / name).read_bytes()[:4] == b"\x89PNG"


def test_sigreg_table_and_cube_left_out_of_spearman_tables(tmp_path):
    sweep = {**SWEEP, "name": "cross", "task": None, "tasks": ["pusht", "cube"],
             "dataset": {"episodes": 80, "max_steps": 40}, "variants": {"lewm": {}, "no_sigreg": {}},
             "train": {"seeds": [0], "epochs": 1}}
    store, _ = fill(tmp_path / "s", sweep=sweep)
    text = write_report(store, tmp_path / "r").read_text()
    assert "### SIGReg effect (LeWM vs No-SIGReg)" in text
    sigreg = text.split("### SIGReg effect")[1].split("###")[0]
    cube_row = [line for line in sigreg.splitlines() if line.startswith("| cube")][0]
    assert "excluded" in cube_row and "1.005" in cube_row and "(n=" in cube_row
    assert "Plan-Real Spearman (pusht)" in text and "Plan-Real Spearman (cube)" not in text
    support = text.split("### Spearman support")[1].split("###")[0]
    cube = [line for line in support.splitlines() if line.startswith("| cube")]
    assert cube and all("| 5 | 0 | 5 | excluded: tie-dominated" in line for line in cube)
    assert "cost_range_ratio" in text.split("### Other diagnostics (cube)")[1]


def test_compare_is_across_training_seeds_with_the_per_unit_test_second(synth):
    store, _ = synth
    samples = unit_samples(store, "online_success")[("synth", "pusht", 2, "online_success")]
    rows = [r for r in compare(store, "lewm", "online_success") if r.epoch == 2]
    assert rows
    for row in rows:
        c = row.comparison
        assert (c.test, c.seeds, c.std_over, c.note) == ("across seeds", 3, "training seeds", "")
        means = {arm: per_seed_means(units) for arm, units in samples.items()}
        seeds = sorted(means["lewm"])
        v, b = [means[c.variant][s] for s in seeds], [means["lewm"][s] for s in seeds]
        assert c.p_t == pytest.approx(sst.ttest_rel(v, b).pvalue)
        keys = sorted(samples["lewm"], key=repr)
        pooled = sst.ttest_rel([samples[c.variant][k] for k in keys], [samples["lewm"][k] for k in keys])
        assert c.unit_p_t == pytest.approx(pooled.pvalue)
        assert c.ci_low <= c.diff <= c.ci_high


def test_compare_applies_holm_across_its_whole_table_and_says_so(synth):
    store, _ = synth
    rows = compare(store, "lewm")
    assert all(r.comparison is not None for r in rows)   # the references' rows are no arm and no error
    cmps = [r.comparison for r in rows]
    assert not {c.variant for c in cmps} & {"oracle", "greedy", "random"}
    p = np.array([c.p_t for c in cmps])
    np.testing.assert_allclose([c.p_t_holm for c in cmps], holm(p))
    assert {c.family for c in cmps} == {int(np.isfinite(p).sum())}
    assert len({r.metric for r in rows}) > 1 and len({r.epoch for r in rows}) > 1   # one family across them
    text = format_compare(rows, "table")
    assert f"across this whole table, {int(np.isfinite(p).sum())} tests" in text
    assert "test=across seeds (primary)" in text and "cluster bootstrap" in text
    assert "mean ± std: over std_over" in text
    data = json.loads(format_compare(rows, "json"))
    assert all({"test", "seeds", "std_over", "unit_p_t", "family", "real_cost"} <= set(d) for d in data)


def test_one_training_seed_is_said_in_compare_and_in_every_report_table_with_p(tmp_path):
    sweep = {**SWEEP, "name": "one", "train": {"seeds": [0], "epochs": 1}}
    store, _ = fill(tmp_path / "s", sweep=sweep)
    rows = compare(store, "lewm")
    assert rows and all(r.comparison.note == ONE_SEED_NOTE for r in rows)
    # success on the same episodes by exact McNemar, every other metric by the per-unit paired t
    assert all(r.comparison.test == (MCNEMAR if r.metric == "online_success" else "per unit") for r in rows)
    assert ONE_SEED_NOTE in format_compare(rows, "table") and f"test={MCNEMAR}" in format_compare(rows, "table")
    text = write_report(store, tmp_path / "r").read_text()
    blocks = text.split("\n### ")[1:]
    with_p = [b for b in blocks if "p=" in b]
    assert with_p and all(ONE_SEED_NOTE in b for b in with_p)


def _blocks(text: str) -> list[str]:
    return text.split("\n### ")[1:]


def test_report_states_its_primary_endpoints_holm_family_and_what_every_std_is_over(synth, tmp_path):
    store, _ = synth
    text = write_report(store, tmp_path / "r").read_text()
    family = text.split("### Primary endpoints")[1].split("\n### ")[0]
    rows = [r for r in compare(store, "lewm") if r.task == "pusht"]
    # the primary family: the declared endpoints (default: online success, Plan-Real on the planning cost) at
    # the last epoch; PushT plans on pose and the synthetic store holds Plan-Real on the paper cost only
    primary = [r for r in rows if r.metric == "online_success" and r.epoch == 2 and math.isfinite(r.comparison.p_t)]
    assert f"- pusht: {len(primary)} tests: 1 metric (online_success) x 1 epoch (2) x 2 variants" in family
    assert "no result yet for plan_real_spearman (pose)" in family
    assert "across 3 training seeds" in family and "t-interval on the per-seed differences" in family
    # the report's Holm p equals Holm by its definition over that family, and nothing else is adjusted
    holm_p = dict(zip([r.comparison.variant for r in primary], holm([r.comparison.p_t for r in primary])))
    success = text.split("### Online success (%)")[1].split("###")[0]
    for variant, adj in holm_p.items():
        line = [ln for ln in success.splitlines() if ln.startswith(f"| {variant} | pusht |")][0]
        assert f"(Holm {adj:.3f})" in line
        row = [ln for ln in family.splitlines() if ln.startswith(f"| pusht | online_success | {variant} |")][0]
        assert f"| {adj:.3f} | 3 |" in row   # Holm p and seeds, then the spread and the detectable difference
    spearman = text.split("### Plan-Real Spearman (pusht)")[1].split("\n### ")[0]
    assert "(exploratory)" in spearman and "p=" in spearman   # the paper-cost test: shown, unadjusted
    for block in _blocks(text):
        if any(" ± " in ln for ln in block.splitlines() if ln.startswith("|")):
            assert "± is the std over training seeds" in block, block.splitlines()[0]


def test_paper_and_pose_real_costs_are_never_paired_and_references_are_no_arm():
    def units(shift, cost):
        return {(("train_seed", s), ("real_cost", cost), ("pair", u)): 0.1 * u + shift + 0.01 * s * u
                for s in range(2) for u in range(4)}
    arms = {"lewm": {**units(0.0, "paper"), **units(0.5, "pose")},
            "dalewm": {**units(0.1, "paper"), **units(0.9, "pose")}}
    split = by_real_cost(arms)
    assert set(split) == {"paper", "pose"}
    assert all(len(u) == 8 and all("real_cost" not in dict(k) for k in u) for a in split.values() for u in a.values())
    paper = compare_table(split["paper"], "lewm")[0]
    pose = compare_table(split["pose"], "lewm")[0]
    assert paper.diff == pytest.approx(0.1) and pose.diff == pytest.approx(0.4)
    greedy = {(("train_seed", None), ("eval_seed", 0), ("episode", e)): 1.0 for e in range(4)}
    assert not has_training_seed(greedy) and has_training_seed(arms["lewm"])


def test_real_cost_is_a_queryable_coordinate_paired_on_and_shown_side_by_side(tmp_path, capsys):
    from orchestrator.cli import main

    store, _ = fill(tmp_path / "s", pose=True)
    rows = load_rows(store)
    pose = filter_rows(rows, where=parse_where(["real_cost=pose"]))
    assert pose and {r["metric"] for r in pose} == {"plan_real_spearman", "margin_p", "margin_kappa", "margin_tau_a",
                                                    "plan_real_spearman_agent_only"}
    assert {r["stage"] for r in pose} == {"plan_real.pose", "margin.pose"}
    paper = filter_rows(rows, "plan_real_spearman", parse_where(["real_cost=paper"]))
    assert len(paper) == len(filter_rows(rows, "plan_real_spearman", parse_where(["real_cost=pose"]))) == 3 * 3 * 2
    for metric in ("online_success", "cost_range_ratio", "loss_total"):
        assert all(r["real_cost"] is None for r in filter_rows(rows, metric))
    assert main(["query", "--store", str(store.root), "--where", "real_cost=pose", "--metric", "plan_real_spearman",
                 "--format", "json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out) == 18 and all(r["real_cost"] == "pose" for r in out)

    # paired on real_cost too: one comparison per real cost, each over one real cost's units only
    cmp = [r for r in compare(store, "lewm", "plan_real_spearman") if r.epoch == 2]
    assert sorted({r.real_cost for r in cmp}) == ["paper", "pose"]
    samples = by_real_cost(unit_samples(store, "plan_real_spearman")[("synth", "pusht", 2, "plan_real_spearman")])
    for r in cmp:
        assert r.comparison.n == 3 * 5
        expected = {c.variant: c for c in compare_table(samples[r.real_cost], "lewm", units="pairs")}
        assert r.comparison.diff == pytest.approx(expected[r.comparison.variant].diff)
    diffs = {(r.real_cost, r.comparison.variant): r.comparison.diff for r in cmp}
    assert diffs[("paper", "dalewm(beta=0.3)")] != pytest.approx(diffs[("pose", "dalewm(beta=0.3)")])

    text = write_report(store, tmp_path / "r").read_text()
    plan_real = text.split("### Plan-Real Spearman (pusht)")[1].split("###")[0]
    header = next(line for line in plan_real.splitlines() if line.startswith("| variant"))
    assert "Plan-Real Sp (paper)" in header and "Plan-Real Sp (pose)" in header
    assert "because a latent cost can only be judged aligned against a real cost" in plan_real
    # the agent-only ceiling beside the pose column, read as a ceiling and never tested as a variant
    assert "agent-only (pose)" in header and "a cost that sees only the agent" in plan_real
    lewm = next(line for line in plan_real.splitlines() if line.startswith("| lewm "))
    assert "+0.900 ± 0.000" in lewm
    assert not [r for r in shown_comparisons(store, "synth", "lewm") if r.metric.endswith("_agent_only")]
    assert not [r for r in compare(store, "lewm") if r.metric.endswith("_agent_only")]   # nor in compare
    assert "plan_real_spearman_agent_only" not in text.split("### Other diagnostics (pusht)")[1].split("###")[0]
    other = text.split("### Other diagnostics (pusht)")[1].split("###")[0]
    assert "margin_p (paper)" in other and "margin_p (pose)" in other and "cost_range_ratio |" in other


def test_success_by_difficulty_groups_episodes_by_what_the_references_solve(synth, tmp_path):
    store, _ = synth
    text = write_report(store, tmp_path / "r").read_text()
    section = text.split("### Online success by difficulty (%)")[1].split("\n### ")[0]
    samples = unit_samples(store, "online_success")
    refs = {arm: units for (sweep, task, epoch, m), arms in samples.items() if epoch is None for arm, units in arms.items()}

    def episode(key):   # (evaluation seed, episode): the oracle's units also name the solver that planned them
        return tuple(kv for kv in split_key(key)[1] if kv[0] in ("eval_seed", "episode"))

    greedy = {episode(k): v > 0 for k, v in refs["greedy"].items()}
    rand = {episode(k): v > 0 for k, v in refs["random"].items()}
    hard = {u for u in greedy if not greedy[u] and not rand[u]}
    counts = [len(hard), sum(1 for u in greedy if greedy[u] and not rand[u]), sum(1 for u in rand if rand[u])]
    assert f"| pusht | episodes | {counts[0]} | {counts[1]} | {counts[2]} |" in section
    assert sum(counts) == len(greedy)
    # the oracle's success on the episodes neither floor solves, from its own units
    oracle = [v for k, v in refs["oracle"].items() if episode(k) in hard]
    row = next(ln for ln in section.splitlines() if ln.startswith("| pusht | oracle (reference: ceiling) |"))
    assert row.split(" | ")[2] == f"{np.mean(oracle):.1f}"


def test_every_column_of_a_row_is_filled_from_the_job_and_the_weights_keep_their_own_columns(tmp_path):
    """A row carries exactly the COLUMNS; the reward and value loss weights are ``reward_weight`` and
    ``value_weight``, never the metric's ``value``."""
    from dalewm.model.objective import VARIANTS
    from orchestrator.query import COLUMNS, Unit

    weights = VARIANTS["all_heads"].weights
    unit = Unit("s", "pusht", "all_heads", "all_heads", weights, VARIANTS["all_heads"], 0, "tiny", 1)
    cols = unit.columns()
    assert set(cols) <= set(COLUMNS) and "value" not in cols and "reward" not in cols
    assert (cols["reward_weight"], cols["value_weight"]) == (weights["reward"], weights["value"])
    assert weights["reward"] > 0 and weights["value"] > 0
    store, _ = fill(tmp_path / "s")
    rows = load_rows(store)
    assert rows and all(set(r) == set(COLUMNS) for r in rows)
    dalewm = [r for r in rows if r["variant"] == "dalewm"]
    assert dalewm and all(r["reward_weight"] == 0.0 and r["beta"] > 0 for r in dalewm)
