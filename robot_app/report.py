"""``report.html`` of a run, and ``index.html`` of a folder of runs.

The report is built only from what the run log wrote (events, frames, candidates), so it can be
rebuilt for any run folder, also after a crash.  It holds a summary in words and units and, per
cycle: a table of facts (candidates, rejections by reason, the chosen grasp's score and width, the
estimate and plan times, the outcome and the gripper width after the lift), the captioned reference
and auxiliary views with the candidates (yellow) and the chosen grasp (green) drawn on them, the
reference depth with a colour bar in metres, the cycle's stage times, and an interactive 3D view of
both clouds in the base frame with the candidates as gripper wireframes coloured by score.  The page
is self-contained (``estimator.html_report``).

Examples::

    python -m robot_app.report runs/20260101-120000     # rebuild that run's report.html
    python -m robot_app.report --index runs/            # runs/index.html: one row per run

Exit codes: 0 written, 1 the page could not be written (disk full, read-only folder), 2 not a run
folder or an unreadable run log.
"""

from __future__ import annotations

import argparse
import datetime
import json
import sys
import zipfile
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from estimator.cell import Box
from estimator.geometry import invert, transform_points
from estimator.grasp import GraspSet
from estimator.html_report import ColorScale, Page, esc, format_seconds, image_tag, table
from estimator.pointcloud import cloud_from_depth, voxel_first_indices
from robot_app.clutter import STAGE_OF_STATE, State
from robot_app.runlog import read_events

__all__ = ["ReportError", "CycleFacts", "cycle_facts", "draw_grasps", "main", "write_index", "write_report"]

EXIT_WRITE_FAILED = 1
EXIT_BAD_INPUT = 2

CANDIDATE_BGR = (0, 200, 255)
CHOSEN_BGR = (0, 255, 0)
IMAGE_MAX_WIDTH_PX = 640
# Depth noise compresses badly: the colourised depth is scaled down (which averages it) and coded harder.
DEPTH_MAX_WIDTH_PX = 480
DEPTH_QUALITY = 70
# 3D view: points per cloud after a voxel filter, and how many candidates get a wireframe.
VIEW_VOXEL_M = 0.004
VIEW_MAX_POINTS = 2500
VIEW_PRESAMPLE_POINTS = 30000
VIEW_MAX_GRASPS = 40
REF_COLOUR = "#1f77b4"
AUX_COLOUR = "#ff7f0e"
CHOSEN_COLOUR = "#00c000"

STAGE_WORDS = {"capture": "move and capture", "estimate": "estimate", "select_plan": "select and plan",
               "execute": "execute"}
REJECTION_WORDS = {
    "LOW_SCORE": "score below the minimum", "TOO_WIDE": "wider than the gripper", "OUTSIDE_WORKSPACE":
    "outside the workspace", "TILT": "approach too tilted", "SAFETY": "refused by the safety layer",
    "IK_FAILED": "no IK solution", "LIMITS": "joint limits", "COLLISION": "collision",
}
OUTCOME_WORDS = {
    "SUCCESS": "picked: the gripper still held the object after the lift",
    "SLIPPED": "failed: the gripper closed on nothing or lost the object in the lift",
    "NO_GRASP": "no candidate passed selection and planning",
    "WORKSPACE_EMPTY": "the workspace was empty: the run ended",
    "SAFE_STOP": "the run stopped safely in this cycle",
    "UNFINISHED": "the log ends in this cycle",
}
STOP_WORDS = {
    "WORKSPACE_EMPTY": "the table is clear (no object points left in the workspace)",
    "NO_VALID_GRASP": "no valid grasp was left (cycles without a grasp in a row reached the limit)",
    "ATTEMPT_LIMIT": "the attempt limit was reached",
    "CONSECUTIVE_FAILURES": "too many failed grasps in a row",
    "FAULT": "a fault stopped the run (safe stop)",
    "OPERATOR_STOP": "an operator stop (Ctrl-C or a signal) ended the run (safe stop)",
}


class ReportError(ValueError):
    """The folder is not a readable run log; the message names the file."""


# -- grasps on images --------------------------------------------------------------------------
def _gripper_outline(g: GraspSet, i: int) -> NDArray[np.float64]:
    """Polyline (6, 3) of grasp i's fingers and palm in the set's frame: tip, base, base, tip, then
    the stem (2 points) behind the palm."""
    R, t, w, d = g.rotation[i], g.translation[i], g.width[i], g.depth[i]
    base = -0.02
    local = np.array([[d, -w / 2, 0], [base, -w / 2, 0], [base, w / 2, 0], [d, w / 2, 0],
                      [base, 0, 0], [base - 0.04, 0, 0]])
    return local @ R.T + t


def draw_grasps(image_rgb: NDArray[np.uint8], K: NDArray, grasps_cam: GraspSet, chosen: int | None,
                max_candidates: int = 30) -> NDArray[np.uint8]:
    """Draw grasps (in this camera's frame) onto a copy of the image; the chosen one last and thick."""
    img = cv2.cvtColor(image_rgb, cv2.COLOR_RGB2BGR)
    order = [i for i in np.argsort(-grasps_cam.score)[:max_candidates] if i != chosen]
    if chosen is not None:
        order.append(chosen)
    for i in order:
        pts = _gripper_outline(grasps_cam, i)
        if np.any(pts[:, 2] <= 1e-3):
            continue
        uv = (pts @ K.T)[:, :2] / pts[:, 2:3]
        uv = np.round(uv).astype(np.int32)
        colour, thick = (CHOSEN_BGR, 3) if i == chosen else (CANDIDATE_BGR, 1)
        cv2.polylines(img, [uv[:4]], False, colour, thick, cv2.LINE_AA)
        cv2.line(img, tuple(uv[4]), tuple(uv[5]), colour, thick, cv2.LINE_AA)
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


# -- facts from the events -----------------------------------------------------------------------
@dataclass
class CycleFacts:
    """What one cycle did, from the events.  Times [s], widths [m]; None where the log has no value."""

    cycle: int
    outcome: str = "UNFINISHED"
    candidates: int | None = None
    passed_filters: int | None = None
    rejected: Counter = field(default_factory=Counter)
    chosen: int | None = None
    chosen_score: float | None = None
    chosen_width_m: float | None = None
    width_after_lift_m: float | None = None
    estimate_s: float | None = None
    ref_points: int | None = None
    aux_points: int | None = None
    state_s: dict[str, float] = field(default_factory=lambda: defaultdict(float))
    fault: str | None = None
    table_refine: dict[str, dict] = field(default_factory=dict)  # view -> its ``table_refine`` event

    @property
    def stage_s(self) -> dict[str, float]:
        """Time per summary stage (``clutter.STAGE_OF_STATE``), in stage order."""
        out: dict[str, float] = {}
        for state, stage in STAGE_OF_STATE.items():
            if state.value in self.state_s:
                out[stage] = out.get(stage, 0.0) + self.state_s[state.value]
        return out


def cycle_facts(events: list[dict]) -> dict[int, CycleFacts]:
    """Per-cycle facts; a state's duration is the time to the next state event (or the summary)."""
    facts: dict[int, CycleFacts] = {}

    def of(cycle: int) -> CycleFacts:
        return facts.setdefault(int(cycle), CycleFacts(int(cycle)))

    states = [e for e in events if e["kind"] == "state"]
    end_t = next((e["t_s"] for e in events if e["kind"] == "summary"), events[-1]["t_s"] if events else 0.0)
    for e, t_next in zip(states, [s["t_s"] for s in states[1:]] + [end_t]):
        known = e["state"] in State._value2member_map_
        if known and State(e["state"]) in STAGE_OF_STATE:
            of(e["cycle"]).state_s[e["state"]] += max(0.0, t_next - e["t_s"])
        if e["state"] == State.SAFE_STOP.value and "cycle" in e:
            f = of(e["cycle"])
            f.outcome, f.fault = "SAFE_STOP", e.get("fault") or e.get("reason")
    for e in events:
        kind = e["kind"]
        if kind == "estimate":
            f = of(e["cycle"])
            f.estimate_s, f.candidates = e.get("estimate_s"), e.get("grasps")
            f.ref_points, f.aux_points = e.get("ref_points"), e.get("aux_points")
        elif kind == "candidates":
            f = of(e["cycle"])
            f.candidates, f.passed_filters = e["total"], e["passed"]
            f.rejected.update({str(k): int(v) for k, v in e.get("rejected", {}).items()})
        elif kind == "candidate_rejected":
            of(e["cycle"]).rejected[str(e["reason"])] += 1
        elif kind == "chosen":
            f = of(e["cycle"])
            f.chosen, f.chosen_score, f.chosen_width_m = e["index"], e.get("score"), e.get("width_m")
        elif kind == "verify":
            of(e["cycle"]).width_after_lift_m = e.get("width_after_lift_m")
        elif kind == "attempt":
            of(e["cycle"]).outcome = e["outcome"]
        elif kind == "no_valid_grasp":
            of(e["cycle"]).outcome = "NO_GRASP"
        elif kind == "workspace_empty":
            of(e["cycle"]).outcome = "WORKSPACE_EMPTY"
        elif kind == "table_refine":
            of(e["cycle"]).table_refine[str(e["view"])] = e
    return facts


def _first_bad_line(path: Path) -> int:
    """1-based number of the first line of ``path`` that is not JSON (for the message only)."""
    for number, line in enumerate(path.read_text().splitlines(), 1):
        try:
            json.loads(line)
        except json.JSONDecodeError:
            return number
    return 0


def _load_events(run_dir: Path) -> list[dict]:
    path = run_dir / "events.jsonl"
    if not run_dir.is_dir():
        raise ReportError(f"{run_dir}: no such folder")
    if not path.is_file():
        raise ReportError(f"{path}: missing: not a clutter-removal run folder")
    try:
        events = read_events(path)
    except json.JSONDecodeError as exc:
        raise ReportError(f"{path}: line {_first_bad_line(path)}: not JSON ({exc.msg})") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ReportError(f"{path}: cannot read: {exc}") from None
    if not events:
        raise ReportError(f"{path}: empty: the run logged nothing")
    if not all(isinstance(e, dict) and "kind" in e and "t_s" in e for e in events):
        raise ReportError(f"{path}: not a run log (every line must be an object with 'kind' and 't_s')")
    return events


def _load_arrays(path: Path):
    """A saved frame (``.npz``, as a dict of arrays) or candidate array (``.npy``); ReportError if unreadable."""
    try:
        with open(path, "rb") as f:
            data = np.load(f, allow_pickle=False)
            return dict(data) if isinstance(data, np.lib.npyio.NpzFile) else data
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise ReportError(f"{path}: cannot read: {exc}") from None


# -- words and numbers ----------------------------------------------------------------------------
def _mm(width_m: float | None) -> str:
    return "n/a" if width_m is None else f"{1000.0 * width_m:.1f} mm"


def _pct(rate: float | None) -> str:
    return "n/a" if rate is None else f"{100.0 * rate:.0f} %"


def _words(name: str, table_: dict[str, str]) -> str:
    return table_.get(name, name.replace("_", " ").lower())


def estimator_words(name: str) -> str:
    """The run log's estimator name for people: ``cross_view_post:runs/x/best.pt`` ->
    ``cross-view network (post fusion), checkpoint best.pt (runs/x/best.pt)``."""
    if name == "model_free_antipodal":
        return "model-free antipodal sampler (model_free_antipodal)"
    if name.startswith("cross_view_") and ":" in name:
        fusion, source = name[len("cross_view_"):].split(":", 1)
        weights = "random weights" if source == "random init" else f"checkpoint {Path(source).name} ({source})"
        return f"cross-view network ({fusion} fusion), {weights}"
    return name


def _run_date(run_dir: Path) -> str:
    stamp = run_dir.name[:15]
    try:
        when = datetime.datetime.strptime(stamp, "%Y%m%d-%H%M%S")
        return when.strftime("%Y-%m-%d %H:%M:%S UTC")
    except ValueError:
        mtime = (run_dir / "events.jsonl").stat().st_mtime
        when = datetime.datetime.fromtimestamp(mtime, datetime.timezone.utc)
        return when.strftime("%Y-%m-%d %H:%M UTC") + " (file time)"


# -- the page -----------------------------------------------------------------------------------
def _summary_html(run_dir: Path, summary: dict | None, facts: dict[int, CycleFacts]) -> str:
    if summary is None:
        return ("<p class='note'>The run did not finish: the log has no summary (crash or power cut?). "
                "What it logged is shown below; see events.jsonl.</p>")
    reason = summary.get("stop_reason", "")
    ended = f"{esc(summary.get('final_state', ''))}: {esc(_words(reason, STOP_WORDS))}"
    detail = summary.get("fault") or summary.get("stop_signal")
    if detail:
        ended += f"<br><span class='bad'>{esc(detail)}</span>"
    objects = summary.get("objects_at_start")
    left = summary.get("objects_left")
    rows = [
        ("date", esc(_run_date(run_dir))),
        ("backend", "mock (simulated world)" if summary.get("backend") == "mock" else esc(summary.get("backend"))),
        ("estimator", esc(estimator_words(str(summary.get("estimator", ""))))),
        ("ended", ended),
        ("objects", "n/a (no count on the real robot)" if objects is None else
         f"{objects} at the start, {left if left is not None else 'n/a'} left"),
        ("attempts", f"{summary.get('attempts')} ({summary.get('successes')} successful) in "
                     f"{summary.get('cycles')} cycles"),
        ("grasp success rate", f"{_pct(summary.get('grasp_success_rate'))} (successes / attempts)"),
        ("declutter rate", f"{_pct(summary.get('declutter_rate'))} (objects removed / objects at the start)"),
        ("total time", esc(format_seconds(summary.get("total_time_s")))),
    ]
    logged = summary.get("stage_time_s", {})
    order = list(dict.fromkeys(STAGE_OF_STATE.values()))  # pipeline order, then any other stage
    stages = {k: logged[k] for k in sorted(logged, key=lambda k: order.index(k) if k in order else len(order))}
    total = sum(stages.values()) or 1.0
    n_cycles = max(len(facts), 1)
    stage_rows = [(_words(k, STAGE_WORDS), format_seconds(v), f"{100 * v / total:.0f} %", format_seconds(v / n_cycles))
                  for k, v in stages.items()]
    return ("<h2>Summary</h2><div class='facts'>" + table(rows, raw=True)
            + table(stage_rows, header=["stage", "time", "share", "per cycle"]) + "</div>")


def _refinement_words(event: dict) -> str:
    """One view's ``table_refine`` event in words: the tilt and depth scale error found, and whether applied."""
    if not event.get("inliers"):
        return "no table plane found, not refined"
    found = f"tilt {event['tilt_deg']:.2f} deg, depth {100 * event['scale_error']:+.1f} %"
    return found + (", corrected" if event.get("applied") else ", beyond the limits: NOT corrected")


def _facts_table(f: CycleFacts) -> str:
    rejected = ", ".join(f"{n} {_words(r, REJECTION_WORDS)}" for r, n in f.rejected.most_common()) or "none"
    chosen = "none" if f.chosen is None else f"#{f.chosen}"
    rows = [
        ("candidates", "n/a" if f.candidates is None else str(f.candidates)),
        ("rejected", rejected),
        ("chosen", chosen),
        ("chosen score", "n/a" if f.chosen_score is None else f"{f.chosen_score:.3f}"),
        ("chosen width", _mm(f.chosen_width_m)),
        ("estimate time", format_seconds(f.estimate_s)),
        ("plan time", format_seconds(f.state_s.get(State.PLAN.value)) if State.PLAN.value in f.state_s else "n/a"),
        ("outcome", f"{f.outcome}: {_words(f.outcome, OUTCOME_WORDS)}"),
        ("width after lift", _mm(f.width_after_lift_m)),
    ]
    if f.table_refine:
        rows.append(("camera on the table", "; ".join(f"{view} {_refinement_words(e)}"
                                                      for view, e in f.table_refine.items())))
    if f.fault:
        rows.append(("stopped because", f.fault))
    stages = table([(_words(k, STAGE_WORDS), format_seconds(v)) for k, v in f.stage_s.items()],
                   header=["stage", "time"])
    return "<div class='facts'>" + table(rows) + stages + "</div>"


def _decimated_base_cloud(frame, box: Box | None, rng: np.random.Generator) -> NDArray[np.float64]:
    """(P, 3) base-frame points [m] of one saved view, cropped to ``box``, voxel-filtered, at most
    ``VIEW_MAX_POINTS``."""
    T_base_cam = frame["T_base_camera"]
    # The depth as the app used it (``RunLog.save_frame``; runs before the table refinement have no scale).
    depth_scale = float(frame["depth_scale"]) if "depth_scale" in frame else 1.0
    points = cloud_from_depth(frame["depth_m"] / depth_scale, frame["K"], box, T_base_cam)
    if len(points) > VIEW_PRESAMPLE_POINTS:  # a random subset first: the voxel filter sorts every point
        points = points[rng.choice(len(points), VIEW_PRESAMPLE_POINTS, replace=False)]
    points = transform_points(T_base_cam, points)
    points = points[voxel_first_indices(points, VIEW_VOXEL_M)]
    if len(points) > VIEW_MAX_POINTS:
        points = points[np.sort(rng.choice(len(points), VIEW_MAX_POINTS, replace=False))]
    return points


def _view_3d(ref, aux, grasps_ref: GraspSet, chosen: int | None, box: Box | None, cycle: int):
    """plotly figure: both clouds and the grasps in the base frame, in millimetres."""
    import plotly.graph_objects as go

    rng = np.random.default_rng(cycle)
    fig = go.Figure()
    for name, frame, colour in (("reference view", ref, REF_COLOUR), ("auxiliary view", aux, AUX_COLOUR)):
        if frame is None:
            continue
        mm = np.round(1000.0 * _decimated_base_cloud(frame, box, rng)).astype(np.int16)
        fig.add_trace(go.Scatter3d(x=mm[:, 0], y=mm[:, 1], z=mm[:, 2], mode="markers", name=f"{name} cloud",
                                   marker={"size": 1.6, "color": colour}, hoverinfo="skip"))
    grasps = grasps_ref.transformed(ref["T_base_camera"])
    order = [int(i) for i in np.argsort(-grasps.score)[:VIEW_MAX_GRASPS] if i != chosen]
    if order:
        lo, hi = float(grasps.score[order].min()), float(grasps.score.max())
        hi = hi if hi > lo else lo + 1e-6
        xyz: list = [[], [], []]
        colour: list = []
        for i in order:
            p = np.round(1000.0 * _gripper_outline(grasps, i), 1)
            for segment in (p[:4], p[4:]):
                for axis in range(3):
                    xyz[axis].extend(segment[:, axis].tolist() + [None])
                colour.extend([float(grasps.score[i])] * (len(segment) + 1))
        fig.add_trace(go.Scatter3d(x=xyz[0], y=xyz[1], z=xyz[2], mode="lines", name="candidates", hoverinfo="skip",
                                   line={"color": colour, "colorscale": "Viridis", "cmin": lo, "cmax": hi, "width": 3}))
        centres = np.round(1000.0 * grasps.translation[order], 1)
        fig.add_trace(go.Scatter3d(
            x=centres[:, 0], y=centres[:, 1], z=centres[:, 2], mode="markers", name="candidate centres",
            marker={"size": 3, "color": grasps.score[order].round(4), "colorscale": "Viridis", "cmin": lo,
                    "cmax": hi, "colorbar": {"title": {"text": "score"}, "len": 0.6}},
            text=[f"#{i}: score {grasps.score[i]:.3f}, width {1000 * grasps.width[i]:.1f} mm" for i in order],
            hoverinfo="text"))
    if chosen is not None:
        p = np.round(1000.0 * _gripper_outline(grasps, chosen), 1).tolist()
        x, y, z = (list(axis) for axis in zip(*(p[:4] + [[None] * 3] + p[4:])))
        fig.add_trace(go.Scatter3d(x=x, y=y, z=z, mode="lines", name=f"chosen #{chosen}", hoverinfo="name",
                                   line={"color": CHOSEN_COLOUR, "width": 9}))
    fig.update_layout(
        scene={"aspectmode": "data", "xaxis": {"title": {"text": "x [mm]"}}, "yaxis": {"title": {"text": "y [mm]"}},
               "zaxis": {"title": {"text": "z [mm]"}}, "camera": {"eye": {"x": -0.95, "y": -0.95, "z": 0.8}}},
        legend={"x": 0, "y": 1}, margin={"l": 0, "r": 0, "t": 10, "b": 0})
    return fig


def _cycle_html(page: Page, run_dir: Path, f: CycleFacts, box: Box | None) -> None:
    frames = run_dir / "frames"
    ref = _load_arrays(frames / f"cycle_{f.cycle:03d}_ref.npz")
    aux_path = frames / f"cycle_{f.cycle:03d}_aux.npz"
    aux = _load_arrays(aux_path) if aux_path.exists() else None
    cand_path = run_dir / "candidates" / f"cycle_{f.cycle:03d}.npy"
    grasps = GraspSet.from_array(_load_arrays(cand_path)) if cand_path.exists() else GraspSet.empty()
    pick = f.chosen if f.chosen is not None and f.chosen < len(grasps) else None
    drawn = f"{len(grasps)} candidates (yellow, best 30 drawn)" + ("" if pick is None else f", chosen #{pick} (green)")

    page.add(f"<section id='cycle-{f.cycle}'><h2>Cycle {f.cycle}: {esc(f.outcome)}</h2>")
    page.add(_facts_table(f))
    img = draw_grasps(ref["color"], ref["K"], grasps, pick)
    views = [f"<figure>{image_tag(img, 'reference view', max_width_px=IMAGE_MAX_WIDTH_PX)}"
             f"<figcaption><b>Reference view</b> (looks down on the workspace; the estimator's frame): "
             f"{esc(drawn)}.</figcaption></figure>"]
    if aux is not None:
        T_aux_ref = invert(aux["T_base_camera"]) @ ref["T_base_camera"]
        img = draw_grasps(aux["color"], aux["K"], grasps.transformed(T_aux_ref), pick)
        views.append(f"<figure>{image_tag(img, 'auxiliary view', max_width_px=IMAGE_MAX_WIDTH_PX)}"
                     f"<figcaption><b>Auxiliary view</b> (oblique, the second cloud): the same grasps.</figcaption>"
                     "</figure>")
    depth = ref["depth_m"]
    valid = np.isfinite(depth) & (depth > 0)
    scale = ColorScale.of(depth, valid)
    depth_img = image_tag(scale.apply(depth, valid), "reference depth", max_width_px=DEPTH_MAX_WIDTH_PX,
                          quality=DEPTH_QUALITY)
    views.append(f"<figure>{depth_img}"
                 f"{scale.bar('depth [m]')}<figcaption><b>Reference depth</b> in metres "
                 f"({scale.lo:.3f} to {scale.hi:.3f} m, 1st to 99th percentile); black: no depth.</figcaption>"
                 "</figure>")
    page.add("<div class='views'>" + "".join(views) + "</div>")
    page.add("<h3>3D view (base frame, mm): drag to orbit, scroll to zoom</h3>")
    page.add_figure(_view_3d(ref, aux, grasps, pick, box, f.cycle), height_px=520,
                    label=f"cycle {f.cycle} 3D view")
    cropped = "cropped to the workspace" if box is not None else "uncropped: the log names no crop box"
    page.add(f"<p style='font-size:.85em;color:#555'>Blue: reference cloud, orange: auxiliary cloud (both {cropped}, "
             f"decimated to at most {VIEW_MAX_POINTS} points each); wireframes: the best {VIEW_MAX_GRASPS} "
             "candidates coloured by score; green: the chosen grasp.</p></section>")


def _crop_box(events: list[dict]) -> Box | None:
    box = next((e.get("crop_box_base_m") for e in events if e["kind"] == "observation_poses"), None)
    return None if box is None else Box.of(box[0], box[1])


def write_report(run_dir: Path) -> Path:
    """Write ``run_dir/report.html`` (atomic) and return its path.

    Raises:
        ReportError: ``run_dir`` holds no readable run log.
        OSError: the page could not be written; no temporary file is left.
    """
    run_dir = Path(run_dir)
    events = _load_events(run_dir)
    summary = next((e for e in reversed(events) if e["kind"] == "summary"), None)
    facts = cycle_facts(events)
    cycles = sorted(int(p.stem.split("_")[1]) for p in (run_dir / "frames").glob("cycle_*_ref.npz"))
    box = _crop_box(events)
    page = Page(f"crossgrasp run {run_dir.name}")
    page.add(f"<h1>Clutter-removal run {esc(run_dir.name)}</h1>")
    page.add(_summary_html(run_dir, summary, facts))
    if cycles:
        page.add("<p>Cycles: " + " ".join(f"<a href='#cycle-{c}'>{c}</a>" for c in cycles) + "</p>")
    for c in cycles:
        _cycle_html(page, run_dir, facts.get(c, CycleFacts(c)), box)
    return page.write(run_dir / "report.html")


# -- the index of runs ----------------------------------------------------------------------------
def _index_row(run_dir: Path, root: Path) -> list[str]:
    link = (f"<a href='{esc((run_dir / 'report.html').relative_to(root).as_posix())}'>report</a>"
            if (run_dir / "report.html").is_file() else "no report")
    try:
        events = _load_events(run_dir)
    except ReportError as exc:
        return [esc(run_dir.name), "", "", "", "", "", f"<span class='bad'>{esc(exc)}</span>", link]
    summary = next((e for e in reversed(events) if e["kind"] == "summary"), None)
    if summary is None:
        start = next((e for e in events if e["kind"] == "state" and e.get("state") == "INIT"), {})
        return [esc(_run_date(run_dir)), "", esc(estimator_words(str(start.get("estimator", "")))), "", "", "",
                "<span class='bad'>did not finish</span>", link]
    objects = summary.get("objects_at_start")
    return [esc(_run_date(run_dir)), esc(summary.get("backend", "")),
            esc(estimator_words(str(summary.get("estimator", "")))),
            "n/a" if objects is None else f"{objects} ({summary.get('objects_left')} left)",
            _pct(summary.get("declutter_rate")), _pct(summary.get("grasp_success_rate")),
            esc(_words(str(summary.get("stop_reason", "")), STOP_WORDS)), link]


def write_index(root: Path) -> Path:
    """Write ``root/index.html``: one row per run folder (a subfolder with ``events.jsonl``), newest first.

    Raises:
        ReportError: ``root`` is not a folder.
        OSError: the page could not be written.
    """
    root = Path(root)
    if not root.is_dir():
        raise ReportError(f"{root}: no such folder")
    runs = sorted((p for p in root.iterdir() if (p / "events.jsonl").is_file()), key=lambda p: p.name, reverse=True)
    page = Page(f"crossgrasp runs in {root.name or root}")
    page.add(f"<h1>Runs in {esc(root.resolve())}</h1>")
    if runs:
        page.add(table([_index_row(r, root) for r in runs], raw=True, header=[
            "date", "backend", "estimator", "objects", "declutter rate", "grasp success rate", "stopped because",
            "link"]))
    else:
        page.add("<p class='note'>No run folders here (a run folder holds events.jsonl).</p>")
    return page.write(root / "index.html")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m robot_app.report",
                                     description="Rebuild report.html of a run folder, or index.html of a folder "
                                                 "of runs.")
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("run_dir", nargs="?", type=Path, help="a run folder (runs/<timestamp>)")
    group.add_argument("--index", type=Path, metavar="ROOT", help="write ROOT/index.html, one row per run")
    args = parser.parse_args(argv)
    try:
        path = write_index(args.index) if args.index is not None else write_report(args.run_dir)
    except ReportError as exc:
        print(f"report: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:
        print(f"report: the page could not be written: {exc}", file=sys.stderr)
        return EXIT_WRITE_FAILED
    print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
