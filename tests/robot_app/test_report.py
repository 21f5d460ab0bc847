"""report.html of a run and index.html of a folder of runs: content, size, errors, a full disk."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from estimator.html_report import gl3d_bundle_path
from robot_app.cli import main as cli_main
from robot_app.report import VIEW_MAX_POINTS, _decimated_base_cloud, main, write_report
from robot_app.runlog import read_events
from sim.scenes import Scene
from tests.report_fixtures import TOO_WIDE_M
from tests.report_helpers import figure_specs, full_disk_on, text_of, values
from tests.robot_app.app_helpers import demo_data


def cycle_section(page: str, cycle: int) -> str:
    start = page.index(f"<section id='cycle-{cycle}'>")
    return page[start: page.index("</section>", start)]


def test_summary_reads_in_words_and_units(report_run):
    page = (report_run / "report.html").read_text()
    summary = text_of(page[page.index("<h2>Summary</h2>"): page.index("<section")])
    assert "mock (simulated world)" in summary and "scripted_top_object" in summary
    assert "DONE: the table is clear" in summary
    assert "1 at the start, 0 left" in summary and "1 (1 successful) in 2 cycles" in summary
    assert "100 % (successes / attempts)" in summary and "100 % (objects removed" in summary
    assert re.search(r"total time \d+(\.\d+)? s|total time \d+ min \d\d s", summary)
    for stage in ("move and capture", "estimate", "select and plan", "execute"):
        assert stage in summary
    # No raw JSON: no quoted enum names, no dict of stage times on one line.
    assert '"' not in summary and "{" not in summary and "WORKSPACE_EMPTY" not in summary


def test_each_cycle_shows_its_facts_captioned_views_and_depth_colour_bar(report_run):
    page = (report_run / "report.html").read_text()
    events = read_events(report_run / "events.jsonl")
    estimate = next(e for e in events if e["kind"] == "estimate" and e["cycle"] == 0)
    verify = next(e for e in events if e["kind"] == "verify" and e["cycle"] == 0)
    chosen = next(e for e in events if e["kind"] == "chosen")
    states = [e for e in events if e["kind"] == "state"]
    plan = next(i for i, e in enumerate(states) if e["state"] == "PLAN")
    plan_s = states[plan + 1]["t_s"] - states[plan]["t_s"]

    cycle0 = text_of(cycle_section(page, 0))
    assert cycle0.startswith(" Cycle 0: SUCCESS ")
    assert "candidates 2 " in cycle0 and "rejected 1 wider than the gripper " in cycle0
    assert f"chosen #{chosen['index']} " in cycle0 and chosen["index"] == 1  # the too-wide grasp is #0
    assert "chosen score 0.500 " in cycle0 and "chosen width 80.0 mm " in cycle0  # TopObjectEstimator's grasp
    assert f"width after lift {1000 * verify['width_after_lift_m']:.1f} mm " in cycle0
    assert f"estimate time {estimate['estimate_s']:.2f} s " in cycle0
    assert (f"plan time {plan_s:.2f} s " if plan_s < 10 else "plan time ") in cycle0
    assert "outcome SUCCESS: picked" in cycle0
    refined = {e["view"]: e for e in events if e["kind"] == "table_refine" and e["cycle"] == 0}
    assert [refined[v]["applied"] for v in ("ref", "aux")] == [True, True]
    assert (f"camera on the table ref tilt {refined['ref']['tilt_deg']:.2f} deg, depth "
            f"{100 * refined['ref']['scale_error']:+.1f} %, corrected; aux tilt ") in cycle0
    assert "Reference view (looks down" in cycle0 and "2 candidates (yellow, best 30 drawn), chosen #1 (green)" \
        in cycle0
    assert "Auxiliary view" in cycle0 and "Reference depth in metres" in cycle0
    section = cycle_section(page, 0)
    assert section.count("<img src='data:image/webp;base64,") == 3
    assert "class='bar' style='background:linear-gradient(" in section and "depth [m]" in section
    lo, hi = (float(v) for v in re.search(r"\((\d\.\d+) to (\d\.\d+) m, 1st to 99th", cycle0).groups())
    assert 0.4 < lo < hi < 0.8  # the reference camera is 0.6 m above the table

    cycle1 = text_of(cycle_section(page, 1))
    assert cycle1.startswith(" Cycle 1: WORKSPACE_EMPTY ") and "chosen none " in cycle1
    # The old heading the state-machine tests look for, and 3 images per cycle.
    assert "Cycle 0: SUCCESS" in page and page.count("<img") == 3 * 2


def test_3d_view_shows_both_clouds_in_the_base_frame_and_the_grasps(report_run):
    page = (report_run / "report.html").read_text()
    events = read_events(report_run / "events.jsonl")
    lo, hi = (1000 * np.array(c) for c in next(e for e in events if e["kind"] == "observation_poses")
              ["crop_box_base_m"])
    chosen = next(e for e in events if e["kind"] == "chosen")
    specs = figure_specs(page)
    assert len(specs) == 2  # one 3D view per cycle
    traces = {t["name"]: t for t in specs[0]["data"]}
    assert set(traces) == {"reference view cloud", "auxiliary view cloud", "candidates", "candidate centres",
                           "chosen #1"}
    clouds = {}
    for name in ("reference view cloud", "auxiliary view cloud"):
        t = traces[name]
        assert t["type"] == "scatter3d" and t["x"]["dtype"] == "i2"  # millimetres as int16: small
        p = np.stack([values(t[a]) for a in "xyz"], axis=1)
        assert 500 < len(p) <= VIEW_MAX_POINTS
        assert np.all(p >= lo - 1) and np.all(p <= hi + 1)  # cropped to the workspace box
        clouds[name] = p
    assert traces["reference view cloud"]["marker"]["color"] != traces["auxiliary view cloud"]["marker"]["color"]
    # The 5 cm cube stands at the workspace centre: both views see its top face.
    centre = (lo + hi) / 2
    for p in clouds.values():
        top = p[(p[:, 2] > 1000 * 0.045 + lo[2] + 30) & (np.linalg.norm(p[:, :2] - centre[:2], axis=1) < 30)]
        assert len(top) > 20
    # The chosen wireframe's fingertip midpoint is the execution pose the planner used.
    c = traces["chosen #1"]
    xyz = np.stack([values(c[a]) for a in "xyz"], axis=1)
    tips_mid = (xyz[0] + xyz[3]) / 2
    assert np.allclose(tips_mid, 1000 * np.array(chosen["T_base_grasp"])[:3, 3], atol=0.2)
    assert c["line"]["color"] == "#00c000" and c["line"]["width"] > traces["candidates"]["line"]["width"]
    # The other candidate is drawn and coloured by its score.
    assert set(values(traces["candidates"]["line"]["color"])) == {0.9}
    assert "score 0.900, width 200.0 mm" in traces["candidate centres"]["text"][0] and TOO_WIDE_M == 0.2
    # Self-contained: plotly.js embedded once, nothing loaded from elsewhere.
    assert page.count("id='plotly-gz'") == 1
    assert not re.search(r"(src|href)=['\"]?(https?:)?//", page)


def seven_cycle_copy(run: Path, dest: Path) -> Path:
    """A run folder whose 7 cycles repeat ``run``'s cycle 0 (same images, events and candidates)."""
    (dest / "frames").mkdir(parents=True)
    (dest / "candidates").mkdir()
    events = read_events(run / "events.jsonl")
    first = next(i for i, e in enumerate(events) if e["kind"] == "state" and e["state"] == "MOVE_REF")
    cycle0 = [e for e in events[first:] if e.get("cycle") == 0]
    span = events[-1]["t_s"] - cycle0[0]["t_s"]
    out = events[:first]
    for c in range(7):
        out += [{**e, "cycle": c, "t_s": e["t_s"] + c * span} for e in cycle0]
        for view in ("ref", "aux"):
            shutil.copy(run / "frames" / f"cycle_000_{view}.npz", dest / "frames" / f"cycle_{c:03d}_{view}.npz")
        shutil.copy(run / "candidates" / "cycle_000.npy", dest / "candidates" / f"cycle_{c:03d}.npy")
    out += [{**e, "t_s": e["t_s"] + 7 * span} for e in events if e["kind"] == "summary"]
    (dest / "events.jsonl").write_text("".join(json.dumps(e) + "\n" for e in out))
    return dest


@pytest.mark.skipif(not gl3d_bundle_path().is_file(),
                    reason=f"plotly.js gl3d bundle not installed at {gl3d_bundle_path()} (make setup installs it "
                           "with npm); the full bundle alone is 2 MB embedded")
def test_a_seven_cycle_report_is_under_2_mb(report_run, tmp_path):
    path = write_report(seven_cycle_copy(report_run, tmp_path / "seven"))
    page = path.read_text()
    assert page.count("<section id='cycle-") == 7 and len(figure_specs(page)) == 7
    assert path.stat().st_size < 2_000_000, path.stat().st_size


def test_index_has_one_row_per_run(report_run, tmp_path, capsys):
    root = tmp_path / "runs"
    shutil.copytree(report_run, root / "20260101-120000")
    unfinished = root / "20260102-090000"
    unfinished.mkdir(parents=True)
    lines = (report_run / "events.jsonl").read_text().splitlines()
    (unfinished / "events.jsonl").write_text("\n".join(lines[:5]) + "\n")
    corrupt = root / "20260103-100000"
    corrupt.mkdir()
    (corrupt / "events.jsonl").write_text('{"t_s": 0, "kind": "state"}\nnot json\n{"t_s": 1, "kind": "state"}\n')
    (root / "calibration").mkdir()  # not a run folder: no row

    assert main(["--index", str(root)]) == 0
    assert capsys.readouterr().out.strip() == str(root / "index.html")
    page = (root / "index.html").read_text()
    rows = [text_of(r) for r in re.findall(r"<tr>(.*?)</tr>", page)[1:]]
    assert len(rows) == 3
    assert "20260103-100000" in rows[0] and "events.jsonl: line 2: not JSON" in rows[0]
    assert "2026-01-02 09:00:00 UTC" in rows[1] and "did not finish" in rows[1]
    assert " ".join(rows[2].split()) == ("2026-01-01 12:00:00 UTC mock scripted_top_object 1 (0 left) 100 % 100 % "
                                         "the table is clear (no object points left in the workspace) report")
    assert "href='20260101-120000/report.html'" in page


def test_report_cli_names_missing_empty_and_corrupt_run_folders(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    blank = tmp_path / "blank"
    blank.mkdir()
    (blank / "events.jsonl").write_text("")
    corrupt = tmp_path / "corrupt"
    corrupt.mkdir()
    (corrupt / "events.jsonl").write_bytes(b'{"t_s": 0, "kind": "state"}\n\x00\xff garbage\n{"t_s": 1}\n')
    cases = {tmp_path / "missing": "no such folder", empty: "events.jsonl: missing: not a clutter-removal run folder",
             blank: "events.jsonl: empty", corrupt: "events.jsonl: "}
    for folder, message in cases.items():
        assert main([str(folder)]) == 2
        err = capsys.readouterr().err
        assert err.startswith("report: ") and message in err and "Traceback" not in err
        assert not (folder / "report.html").exists()


def test_full_disk_while_rebuilding_a_report(report_run, tmp_path, monkeypatch, capsys):
    run = shutil.copytree(report_run, tmp_path / "run")
    (run / "report.html").unlink()
    full_disk_on(monkeypatch, "report.html")
    assert main([str(run)]) == 1
    out, err = capsys.readouterr()
    assert out == "" and "report: the page could not be written: [Errno 28] No space left on device" in err
    assert sorted(p.name for p in run.iterdir()) == ["candidates", "events.jsonl", "frames", "summary.json"]


def test_full_disk_while_the_cli_writes_the_report(tmp_path, monkeypatch, capsys):
    scene = tmp_path / "empty_table.json"  # the run ends in its first cycle: table clear
    Scene(seed=-1, layout="test", object_ids=np.zeros(0, np.int64), poses=np.zeros((0, 4, 4))).save(scene)
    data = demo_data()
    data["mock"]["scene_file"] = str(scene)
    config = tmp_path / "demo.yaml"
    config.write_text(yaml.safe_dump(data))
    full_disk_on(monkeypatch, "report.html")
    run = tmp_path / "cli"
    code = cli_main(["--config", str(config), "--run-dir", str(run)])
    out, err = capsys.readouterr()
    assert code == 1, out + err
    assert "clutter-removal: the report could not be written: OSError: [Errno 28] No space left on device" in err
    assert "report.html" not in out and "declutter rate" in out  # the summary is still printed
    assert (run / "summary.json").exists() and not (run / "report.html").exists()
    assert not [p.name for p in run.iterdir() if p.name.startswith(".")]  # no temporary file left


def test_the_3d_view_divides_the_depth_by_the_scale_the_app_found(report_run):
    frame = dict(np.load(report_run / "frames" / "cycle_000_ref.npz"))
    assert float(frame["depth_scale"]) == pytest.approx(1.0, abs=0.03)  # the app's correction, within its limit
    plain = {**frame, "depth_scale": np.float64(1.0)}
    scaled = {**frame, "depth_m": frame["depth_m"] * 1.02, "depth_scale": np.float64(1.02)}
    old_log = {k: v for k, v in frame.items() if k != "depth_scale"}  # runs before the refinement
    clouds = [_decimated_base_cloud(f, None, np.random.default_rng(0)) for f in (plain, scaled, old_log)]
    np.testing.assert_allclose(clouds[1], clouds[0], atol=1e-6)
    np.testing.assert_array_equal(clouds[2], clouds[0])
