"""``report.html`` of a hand-eye calibration, written into its capture folder.

Shows the result (the chosen method's ``T_flange_camera`` and how far it is from the mount configured
at capture time), every method's residuals and board consistency, a plot of the AX = XB residual of
every pose pair per method (rotation [deg] and translation [mm]), the reprojection error of every view,
and each view's image with the detected ChArUco corners and, for a fitted pose, the board axes.  The
page is self-contained (``estimator.html_report``).

Example:
    >>> outcome = solve_capture("runs/calibration/20260101-120000")   # doctest: +SKIP
    >>> write_calibration_report(outcome)                              # doctest: +SKIP
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from calibration.detection import BoardObservation, DetectionConfig
from calibration.io import load_capture, read_color
from calibration.procedure import CalibrationOutcome
from calibration.solve import pair_residuals
from estimator.geometry import invert, rotation_angle
from estimator.html_report import Page, esc, image_tag, table

__all__ = ["REPORT_FILE", "write_calibration_report"]

REPORT_FILE = "report.html"
THUMB_WIDTH_PX = 360
CORNER_BGR = (0, 200, 255)


def _annotated(image_rgb: NDArray[np.uint8], obs: BoardObservation, K: NDArray, axis_m: float) -> NDArray[np.uint8]:
    """The view with its detected corners (circles) and, for a fitted pose, the board axes."""
    img = cv2.cvtColor(image_rgb, cv2.COLOR_RGB2BGR)
    radius = max(2, img.shape[1] // 200)
    for u, v in np.round(obs.detection.corners_px).astype(int):
        cv2.circle(img, (int(u), int(v)), radius, CORNER_BGR, -1, cv2.LINE_AA)
    if obs.T_camera_board is not None:
        rvec = cv2.Rodrigues(obs.T_camera_board[:3, :3])[0]
        cv2.drawFrameAxes(img, K, np.zeros(5), rvec, obs.T_camera_board[:3, 3], axis_m, max(2, radius))
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def _view_caption(index: int, obs: BoardObservation) -> str:
    corners = f"{len(obs.detection)} corners, {obs.detection.num_markers} markers"
    err = f", reprojection {obs.reprojection_px:.3f} px" if np.isfinite(obs.reprojection_px) else ""
    verdict = "<span class='good'>used</span>" if obs.ok else \
        f"<span class='bad'>rejected: {esc(obs.status.value.replace('_', ' '))}</span>"
    return f"<b>view {index}</b>: {verdict}; {esc(corners + err)}"


def _residual_figure(outcome: CalibrationOutcome):
    """Per-pair AX = XB residuals of every method: rotation and translation side by side."""
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    usable = [f for f in outcome.frames if f.observation.ok]
    F = np.stack([f.T_base_flange for f in usable])
    C = np.stack([f.observation.T_camera_board for f in usable])
    fig = make_subplots(rows=1, cols=2, subplot_titles=("rotation residual [deg]", "translation residual [mm]"))
    rng = np.random.default_rng(0)
    names = [s.method for s in outcome.result.solutions]
    for k, solution in enumerate(outcome.result.solutions):
        rot, trans, i, j = pair_residuals(F, C, solution.T_flange_camera)
        x = k + rng.uniform(-0.18, 0.18, len(rot))
        hover = [f"{solution.method}: views {usable[a].index}-{usable[b].index}" for a, b in zip(i, j)]
        for col, values, rms in ((1, rot, solution.residuals.rotation_deg_rms),
                                 (2, trans, solution.residuals.translation_mm_rms)):
            fig.add_trace(go.Scatter(x=x, y=np.round(values, 4), mode="markers", name=solution.method,
                                     legendgroup=solution.method, showlegend=col == 1, text=hover,
                                     marker={"size": 5, "opacity": 0.6, "color": f"hsl({60 * k},65%,45%)"}),
                          row=1, col=col)
            fig.add_trace(go.Scatter(x=[k], y=[round(rms, 4)], mode="markers", legendgroup=solution.method,
                                     showlegend=False, name=f"{solution.method} RMS", hoverinfo="name+y",
                                     marker={"symbol": "line-ew-open", "size": 34, "line": {"width": 3},
                                             "color": "#222"}),
                          row=1, col=col)
    for col in (1, 2):
        fig.update_xaxes(tickvals=list(range(len(names))), ticktext=names, row=1, col=col)
    fig.update_yaxes(rangemode="tozero")
    fig.update_layout(legend={"orientation": "h", "y": -0.15})
    return fig


def _reprojection_figure(outcome: CalibrationOutcome, detection: DetectionConfig | None):
    import plotly.graph_objects as go

    seen = [f for f in outcome.frames if np.isfinite(f.observation.reprojection_px)]
    fig = go.Figure(go.Scatter(
        x=[f.index for f in seen], y=[round(f.observation.reprojection_px, 4) for f in seen], mode="markers",
        marker={"size": 8, "color": ["#2a2" if f.observation.ok else "#c22" for f in seen]},
        text=[f.observation.status.value for f in seen], name="views"))
    if detection is not None:
        fig.add_hline(y=detection.max_reprojection_px, line_dash="dash",
                      annotation_text=f"limit {detection.max_reprojection_px:g} px")
    fig.update_xaxes(title_text="view")
    fig.update_yaxes(title_text="RMS reprojection error [px]", rangemode="tozero")
    return fig


def write_calibration_report(outcome: CalibrationOutcome, *, detection: DetectionConfig | None = None,
                             path: Path | None = None) -> Path:
    """Write the report (default ``<capture folder>/report.html``) atomically and return its path.

    ``detection`` (the thresholds the frames were judged by) adds the limit to the reprojection plot.

    Raises:
        OSError: the page could not be written (no temporary file is left).
        ConfigError: the capture folder's ``capture.yaml`` or an image cannot be read.
    """
    folder = Path(outcome.capture_dir)
    manifest = load_capture(folder)
    K = manifest.intrinsics.K
    result, best = outcome.result, outcome.result.best
    used = sum(f.observation.ok for f in outcome.frames)

    configured = np.asarray(manifest.T_flange_camera_configured, dtype=np.float64)
    delta = invert(configured) @ best.T_flange_camera
    t_mm = 1000.0 * best.T_flange_camera[:3, 3]
    page = Page(f"hand-eye calibration {folder.name}")
    page.add(f"<h1>Hand-eye calibration {esc(folder.name)}</h1>")
    facts = [
        ("capture folder", str(folder)),
        ("views", f"{len(outcome.frames)} captured, {used} used"),
        ("chosen method", f"{best.method} (lowest score: translation RMS plus rotation RMS as a displacement at the "
                          "board)"),
        ("T_flange_camera translation", f"({t_mm[0]:.2f}, {t_mm[1]:.2f}, {t_mm[2]:.2f}) mm"),
        ("change from the configured mount", f"{1000.0 * np.linalg.norm(delta[:3, 3]):.2f} mm, "
                                             f"{np.rad2deg(rotation_angle(delta[:3, :3], np.eye(3))):.3f} deg"),
        ("AX = XB residual (RMS)", f"{best.residuals.rotation_deg_rms:.4f} deg, "
                                   f"{best.residuals.translation_mm_rms:.3f} mm over {best.residuals.pairs} pairs"),
        ("board position spread (RMS)", f"{best.consistency.position_mm_rms:.3f} mm"),
    ]
    page.add("<h2>Result</h2>" + table(facts))
    rows, classes = [], []
    for s in result.solutions:
        r, c = s.residuals, s.consistency
        rows.append([s.method, round(s.score_mm, 3), round(r.rotation_deg_rms, 4), round(r.rotation_deg_max, 3),
                     round(r.translation_mm_rms, 3), round(r.translation_mm_max, 2), round(c.position_mm_rms, 3),
                     round(c.position_mm_max, 2), round(c.rotation_deg_rms, 4)])
        classes.append("chosen" if s is best else "")
    for name, why in result.failed.items():
        rows.append([name, f"failed: {why}", "", "", "", "", "", "", ""])
        classes.append("")
    page.add("<h2>Methods</h2>" + table(rows, header=[
        "method", "score [mm]", "rot RMS [deg]", "rot max [deg]", "t RMS [mm]", "t max [mm]", "board pos RMS [mm]",
        "board pos max [mm]", "board rot RMS [deg]"], row_classes=classes))
    page.add("<h2>AX = XB residual of every pose pair</h2>")
    page.add_figure(_residual_figure(outcome), height_px=420, label="residuals per method")
    page.add("<p style='font-size:.85em;color:#555'>Dots: one pose pair each (spread sideways to be seen); "
             "black bar: the method's RMS. The chosen row of the table is green.</p>")
    page.add("<h2>Views</h2>")
    page.add_figure(_reprojection_figure(outcome, detection), height_px=300, label="reprojection error per view")
    if outcome.plan is not None and outcome.plan.rejected:
        page.add("<h3>Poses skipped before moving</h3>" + table(
            [(r.index, r.reason.value.replace("_", " "), r.detail) for r in outcome.plan.rejected],
            header=["pose", "reason", "detail"]))
    records = {r.index: r for r in manifest.records}
    axis_m = 2.0 * manifest.board.square_length_m
    thumbs = []
    for f in outcome.frames:
        record = records.get(f.index)
        if record is None:
            continue
        img = _annotated(read_color(folder, record), f.observation, K, axis_m)
        thumbs.append(f"<figure>{image_tag(img, f'view {f.index}', max_width_px=THUMB_WIDTH_PX, quality=75)}"
                      f"<figcaption>{_view_caption(f.index, f.observation)}</figcaption></figure>")
    page.add("<p style='font-size:.85em;color:#555'>Yellow: detected ChArUco corners; axes: the fitted board "
             "pose (x red, y green, z blue).</p><div class='thumbs'>" + "".join(thumbs) + "</div>")
    return page.write(path or folder / REPORT_FILE)
