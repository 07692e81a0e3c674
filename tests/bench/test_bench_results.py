"""Benchmark figures have one source: the results files under bench/results/. docs/benchmarks.md is what
its sections and those files render to, and every measured figure of the cost estimate is the file's
figure (times a declared unit change), so a page or an estimate that disagrees with the JSON fails here."""

from __future__ import annotations

import json
import math
import re
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "bench"))

import render_benchmarks as rb  # noqa: E402
from results_file import RESULTS, all_results, check_figures, write_results  # noqa: E402

from orchestrator import cost_estimate as ce  # noqa: E402

RESULTS_FILES = sorted(RESULTS.glob("*.json"))
REF = re.compile(r"\b([a-z_0-9]+)\.([a-z_0-9]+)\b")
SCALES = (1.0, 1e9, 0.5)   # as declared in FIGURES: the same unit, GFLOP -> FLOP, 2 threads -> one core


@pytest.mark.parametrize("path", RESULTS_FILES, ids=lambda p: p.name)
def test_every_results_file_says_what_measured_it(path):
    data = json.loads(path.read_text())
    assert data["benchmark"] == path.stem
    assert data["command"].strip() and data["provenance"].strip()
    assert re.fullmatch(r"\d{4}-\d{2}-\d{2}", data["date"]), data["date"]
    assert {"cpu", "isa", "cores"} <= set(data["machine"]), data["machine"]
    assert data["figures"] and check_figures(data["figures"])


def test_the_page_is_what_its_sections_and_the_results_render_to():
    assert (REPO / "docs" / "benchmarks.md").read_text() == rb.render(), \
        "docs/benchmarks.md is stale: run python bench/render_benchmarks.py"
    assert rb.main(["--check"]) == 0


def test_every_results_file_is_on_the_page():
    _, used = rb.render_sections(all_results())
    shown = {name.split(".")[0] for name in used}
    estimate = {m.group(1) for f in ce.FIGURES.values() for m in REF.finditer(f.source)}
    missing = {p.stem for p in RESULTS_FILES} - shown - estimate
    assert not missing, f"results files that neither the page nor the estimate reads: {missing}"


def test_every_measured_figure_of_the_estimate_is_read_from_the_results():
    results = all_results()
    runs = results["runs"]["figures"]
    for name, f in ce.FIGURES.items():
        if f.basis != "measured":
            continue
        refs = [(m.group(1), m.group(2)) for m in REF.finditer(f.source)
                if m.group(1) in results and m.group(2) in results[m.group(1)]["figures"]]
        assert refs, (name, f.source)
        if refs[0][0] == "runs":
            continue   # the two figures read off runs, checked below
        file, key = refs[0]
        value = results[file]["figures"][key]
        assert any(math.isclose(f.value, value * s, rel_tol=1e-12) for s in SCALES), (name, f.value, file, key, value)
    assert ce.figure("oracle_s_per_episode[pusht]") == runs["pusht_oracle_minutes"] * 60 / runs["pusht_oracle_episodes"]
    assert ce.figure("sweep_train_clips_per_s[small]") == \
        runs["tworoom_sweep_small_train_steps_per_s"] * runs["tworoom_sweep_small_train_batch"]


def test_a_rerun_benchmark_moves_the_page(tmp_path):
    """The page follows its files: a figure rewritten by a rerun shows on the rendered page."""
    results = tmp_path / "results"
    results.mkdir()
    for p in RESULTS_FILES:
        (results / p.name).write_text(p.read_text())
    data = json.loads((results / "bench_flops.json").read_text())
    write_results("bench_flops", {**data["figures"], "paper_train_gflop_per_clip": 123.456},
                  path=results / "bench_flops.json", argv=["bench_flops.py"])
    sections = tmp_path / "sections"
    sections.mkdir()
    (sections / "a.md.in").write_text("paper: {{bench_flops.paper_train_gflop_per_clip:.2f}} GFLOP per clip, "
                                      "{{bench_flops.paper_train_gflop_per_clip / bench_flops.small_train_gflop_per_clip:.0f}}x small\n")
    page = rb.render(results, sections)
    ratio = 123.456 / data["figures"]["small_train_gflop_per_clip"]
    assert f"paper: 123.46 GFLOP per clip, {ratio:.0f}x small" in page
    assert "`bench/results/bench_flops.json` | `python bench/bench_flops.py`" in page


def test_placeholders_format_and_refuse_what_is_not_there():
    results = {"b": {"figures": {"n": 25189, "x": 72.14, "r": 0.9412, "big": 5.4e6}}}
    out, used = rb.fill("{{b.n}} {{b.x}} {{b.r}} {{b.big / 1e6:.1f}}M {{b.n / b.x:,.0f}} {{max(b.x, b.r):.2f}}", results)
    assert out == f"25,189 72.1 0.941 5.4M {25189 / 72.14:,.0f} 72.14"
    assert used == {"b.n", "b.x", "b.r", "b.big"}
    with pytest.raises(rb.TemplateError, match="b.json has no figure 'missing'"):
        rb.fill("{{b.missing}}", results)
    with pytest.raises(rb.TemplateError, match="no bench/results file"):
        rb.fill("{{nofile.x}}", results)
    with pytest.raises(rb.TemplateError, match="only"):
        rb.fill("{{open('x')}}", results)


def test_a_results_file_holds_numbers_only(tmp_path):
    with pytest.raises(ValueError, match="not a finite number"):
        write_results("bad", {"x": float("nan")}, path=tmp_path / "bad.json")
    with pytest.raises(ValueError, match="not an identifier"):
        write_results("bad", {"a-b": 1.0}, path=tmp_path / "bad.json")
    assert not (tmp_path / "bad.json").exists()
