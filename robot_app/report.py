"""``report.html``: each cycle's two views with the candidate grasps and the chosen one drawn on them.

Built only from what the run log wrote (events, frames, candidates), so it can be rebuilt for any
run folder, also after a crash: ``python -m robot_app.report runs/<timestamp>``.
"""

from __future__ import annotations

import argparse
import base64
import html
import json
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from estimator.geometry import invert
from estimator.grasp import GraspSet
from robot_app.runlog import atomic_write_text, read_events

__all__ = ["draw_grasps", "write_report"]

CANDIDATE_BGR = (0, 200, 255)
CHOSEN_BGR = (0, 255, 0)


def _gripper_outline(g: GraspSet, i: int) -> NDArray[np.float64]:
    """Polyline (6, 3) of grasp i's fingers and palm in the set's frame: tip, base, base, tip."""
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


def _png_data_uri(image_rgb: NDArray[np.uint8]) -> str:
    ok, buf = cv2.imencode(".png", cv2.cvtColor(image_rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return "data:image/png;base64," + base64.b64encode(buf.tobytes()).decode()


def _depth_preview(depth_m: NDArray) -> NDArray[np.uint8]:
    valid = depth_m > 0
    if not valid.any():
        return np.zeros(depth_m.shape + (3,), np.uint8)
    lo, hi = np.percentile(depth_m[valid], [1, 99])
    norm = np.clip((depth_m - lo) / max(hi - lo, 1e-6), 0, 1)
    img = cv2.applyColorMap((255 * (1 - norm)).astype(np.uint8), cv2.COLORMAP_TURBO)
    img[~valid] = 0
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def write_report(run_dir: Path) -> Path:
    """Write ``run_dir/report.html`` (atomic) and return its path."""
    run_dir = Path(run_dir)
    events = read_events(run_dir / "events.jsonl")
    chosen = {e["cycle"]: e["index"] for e in events if e["kind"] == "chosen"}
    attempts = {e["cycle"]: e for e in events if e["kind"] == "attempt"}
    summary = next((e for e in reversed(events) if e["kind"] == "summary"), None)
    cycles = sorted({int(p.stem.split("_")[1]) for p in (run_dir / "frames").glob("cycle_*_ref.npz")})
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'><title>crossgrasp run</title>",
        "<style>body{font-family:sans-serif;margin:1em}img{max-width:48%;margin:2px}"
        "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:2px 6px}</style></head><body>",
        f"<h1>Run {html.escape(run_dir.name)}</h1>",
    ]
    if summary is not None:
        rows = "".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(json.dumps(v))}</td></tr>"
                       for k, v in summary.items() if k not in ("kind", "t_s"))
        parts.append(f"<h2>Summary</h2><table>{rows}</table>")
    else:
        parts.append("<p><b>No summary: the run did not finish (see events.jsonl).</b></p>")
    for c in cycles:
        ref = np.load(run_dir / "frames" / f"cycle_{c:03d}_ref.npz")
        cand_path = run_dir / "candidates" / f"cycle_{c:03d}.npy"
        grasps = GraspSet.from_array(np.load(cand_path)) if cand_path.exists() else GraspSet.empty()
        pick = chosen.get(c)
        outcome = attempts.get(c, {}).get("outcome", "no attempt")
        parts.append(f"<h2>Cycle {c}: {html.escape(str(outcome))}, {len(grasps)} candidates"
                     f"{'' if pick is None else f', chosen #{pick}'}</h2><div>")
        parts.append(f"<img src='{_png_data_uri(draw_grasps(ref['color'], ref['K'], grasps, pick))}'>")
        aux_path = run_dir / "frames" / f"cycle_{c:03d}_aux.npz"
        if aux_path.exists():
            aux = np.load(aux_path)
            T_aux_ref = invert(aux["T_base_camera"]) @ ref["T_base_camera"]
            drawn = draw_grasps(aux["color"], aux["K"], grasps.transformed(T_aux_ref), pick)
            parts.append(f"<img src='{_png_data_uri(drawn)}'>")
        parts.append(f"<img src='{_png_data_uri(_depth_preview(ref['depth_m']))}'></div>")
    parts.append("</body></html>")
    path = run_dir / "report.html"
    atomic_write_text(path, "\n".join(parts))
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Rebuild report.html of a clutter-removal run folder.")
    parser.add_argument("run_dir", type=Path)
    args = parser.parse_args(argv)
    print(write_report(args.run_dir))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
