"""``clutter-bench --quick``: one physics pile cleared by the app loop, its CSV and chart written."""

from __future__ import annotations

import csv
import sys

import numpy as np
import pytest

from robot_app.app_config import load_app_config
from robot_app.clutter_bench import (
    CSV_FIELDS,
    RESULTS_SECTION,
    SHIPPED,
    AuxCopy,
    _results_module,
    bench_rows,
    main,
    parse_args,
)


def test_quick_benchmark_writes_the_attempt_csv_and_the_chart_but_not_results(tmp_path, capsys, monkeypatch):
    loaded = []
    monkeypatch.setattr("robot_app.clutter_bench._results_module", lambda: loaded.append(1))
    # Convex objects (their hull is the collision model: no CoACD run in the test).
    # Two workers for one scene: the process pool's path (spawned workers, pickled jobs and runs).
    assert main(["--quick", "--objects", "102,103,105,106,104", "--out", str(tmp_path), "--workers", "2"]) == 0
    out = capsys.readouterr().out
    with open(tmp_path / "attempts.csv") as f:
        rows = list(csv.DictReader(f))
    assert rows and list(rows[0]) == CSV_FIELDS
    assert {r["layout"] for r in rows} == {"pile"} and {r["estimator"] for r in rows} == {"model_free"}
    assert {r["outcome"] for r in rows} <= {"SUCCESS", "SLIPPED"}
    assert all(float(r["execute_s"]) > 0 for r in rows)
    assert (tmp_path / "clutter_bench.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = [line for line in out.splitlines() if line.startswith("| model_free | pile |")]
    assert len(table) == 1 and f"/ {len(rows)} |" in table[0]  # successes / attempts counts every CSV row
    successes = sum(r["outcome"] == "SUCCESS" for r in rows)
    assert "| pile 0 | " in out and f"| {successes} / {len(rows)} |" in out  # the per-scene table
    assert loaded == [] and RESULTS_SECTION == "clutter_bench"


def test_the_results_writer_loads_from_the_checkout_and_writes_a_section(tmp_path, monkeypatch):
    monkeypatch.delitem(sys.modules, "_results", raising=False)
    results = _results_module()
    assert results is _results_module() and results.CODE_AT_START  # loaded once, at the run's start
    monkeypatch.setattr(results, "RESULTS", tmp_path / "RESULTS.md")
    results.write_section(RESULTS_SECTION, ["| a | b |"], command="clutter-bench")
    text = (tmp_path / "RESULTS.md").read_text()
    assert "<!-- BEGIN clutter_bench -->" in text and "- command: `clutter-bench`" in text and "| a | b |" in text


def test_the_aux_copy_control_feeds_the_reference_view_twice():
    class Recorder:
        name = "learned"

        def predict(self, ref, aux=None, T_ref_aux=None):
            self.seen = (ref, aux, T_ref_aux)
            return "grasps"

    inner = Recorder()
    control = AuxCopy(inner)
    ref, aux = np.zeros((5, 3)), np.ones((7, 3))
    T = np.diag([1.0, -1.0, -1.0, 1.0])
    assert control.predict(ref, aux, T) == "grasps" and control.name == "learned+aux_copy"
    assert inner.seen[0] is ref and inner.seen[1] is ref
    np.testing.assert_array_equal(inner.seen[2], np.eye(4))


def test_the_default_rows_are_the_shipped_estimators_the_cross_view_controls_and_the_demos():
    args = parse_args([])
    demo = load_app_config(args.config).estimator
    assert args.config_row and demo.type == "hybrid"
    rows = bench_rows(args.checkpoint, aux_copy_control=args.aux_copy_control, aux_choice_row=args.aux_choice_row,
                      seed=0, controlled=args.controlled, config_estimator=demo)
    assert [r.name for r in rows] == [
        "model_free", "cpu_small_single", "cpu_small_prefusion", "cpu_small_crossview",
        "cpu_small_crossview+aux_copy", "cpu_small_crossview+aux_occlusion", "cpu_small_topdown",
        "hybrid_cpu_small_topdown"]
    assert rows[-1].estimator is demo and rows[-1].aux_choice == "first_reachable"
    by_name = {r.name: r for r in rows}
    assert by_name["cpu_small_crossview+aux_copy"].aux_copy
    assert by_name["cpu_small_crossview+aux_occlusion"].aux_choice == "occlusion"
    assert all(r.aux_choice == "first_reachable" and not r.aux_copy for r in [*rows[:4], *rows[-2:]])
    # with --checkpoint, the controls go to every two-view checkpoint and never to a single-view one
    single, pre = SHIPPED[0], SHIPPED[1]
    rows = bench_rows([single, pre], aux_copy_control=True, aux_choice_row=False, seed=0)
    assert [r.name for r in rows] == ["model_free", "cpu_small_single", "cpu_small_prefusion",
                                      "cpu_small_prefusion+aux_copy"]
    # a config whose estimator a row already runs adds nothing
    assert not parse_args(["--checkpoint", str(single)]).config_row
    assert bench_rows([single], aux_copy_control=False, aux_choice_row=False, seed=0,
                      config_estimator=rows[1].estimator) == rows[:2]


def test_a_missing_checkpoint_is_one_line(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        parse_args(["--checkpoint", str(tmp_path / "none.pt")])
    assert exit_.value.code == 2 and f"no checkpoint at {tmp_path / 'none.pt'}" in capsys.readouterr().err


def test_the_statement_weighs_each_difference_against_the_spread():
    from robot_app.clutter_bench import statement_lines

    table = {("model_free", "pile"): {"gsr": (80.0, 5.0), "dr": (60.0, 2.0)},
             ("cpu_small_crossview", "pile"): {"gsr": (84.0, 3.0), "dr": (70.0, 4.0)},
             ("cpu_small_single", "pile"): {"gsr": (95.0, 1.0), "dr": (70.0, 0.0)}}
    lines = statement_lines(table)
    pile = next(line for line in lines if line.startswith("- pile:"))
    assert "vs `model_free` GSR +4.0 (spread 5.0: within the spread), DR +10.0 (spread 4.0: better)" in pile
    assert "vs `cpu_small_single` GSR -11.0 (spread 3.0: worse), DR +0.0 (spread 4.0: within the spread)" in pile
    assert statement_lines({("model_free", "pile"): table[("model_free", "pile")]}) == []
