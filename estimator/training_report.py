"""``<out>/report.html`` of a training run: loss curves per term, learning rate, AP per split, and the
run's config and model card when they are in the folder.

Reads ``<out>/metrics.jsonl`` as ``grasp-train`` writes it, one JSON object per line, of two kinds::

    {"kind": "train", "step": 120, "epoch": 1, "wall_s": 35.2, "lr": 0.001,
     "loss": {"total": 1.9, "objectness": 0.4, "graspness": 0.2, "view": 0.3, "score": 0.5, ...}}
    {"kind": "val", "step": 500, "epoch": 2, "wall_s": 140.0, "split": "val", "frames": 64,
     "AP": 12.5, "AP0.8": 15.0, "AP0.4": 9.1}

A torn last line (a run still writing, or killed) is ignored; any other malformed line is a
``MetricsError`` naming the file and line.  Non-finite losses (a diverged run) are shown as gaps and
counted.  Losses are plotted on a log axis when every plotted value is positive.

Example:
    >>> write_training_report(Path("runs/train/cpu_small"))   # doctest: +SKIP
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from estimator.html_report import Page, esc, format_seconds, table

__all__ = ["MetricsError", "TrainingMetrics", "read_metrics", "write_training_report"]

METRICS_FILE = "metrics.jsonl"
REPORT_FILE = "report.html"
CONFIG_FILE = "config.yaml"
MODEL_CARD_GLOB = "model_card*"
AP_KEYS = ("AP", "AP0.8", "AP0.4")
# Longer loss curves are averaged over equal runs of steps down to this many points.
MAX_CURVE_POINTS = 2000


class MetricsError(ValueError):
    """``metrics.jsonl`` is missing or malformed; the message names the file and line."""


@dataclass(frozen=True)
class TrainingMetrics:
    """The records of ``metrics.jsonl``, in file order."""

    train: list[dict]
    val: list[dict]
    ignored: int  # records of other kinds


def _number(record: dict, key: str, where: str, *, finite: bool = True) -> float:
    value = record.get(key)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise MetricsError(f"{where}: '{key}' must be a number, got {value!r}")
    if finite and not math.isfinite(value):
        raise MetricsError(f"{where}: '{key}' must be finite, got {value}")
    return float(value)


def read_metrics(path: Path) -> TrainingMetrics:
    """Parse and check ``metrics.jsonl`` (module docstring)."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:
        raise MetricsError(f"{path}: missing") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise MetricsError(f"{path}: cannot read: {exc}") from None
    train, val, ignored = [], [], 0
    for number, line in enumerate(lines, 1):
        where = f"{path}: line {number}"
        if not line.strip():
            continue
        try:
            record = json.loads(line)
        except json.JSONDecodeError as exc:
            if number == len(lines):
                break  # torn last line
            raise MetricsError(f"{where}: not JSON ({exc.msg})") from None
        if not isinstance(record, dict):
            raise MetricsError(f"{where}: expected an object, got {type(record).__name__}")
        for key in ("step", "epoch", "wall_s"):
            _number(record, key, where)
        if record.get("kind") == "train":
            _number(record, "lr", where)
            loss = record.get("loss")
            if not isinstance(loss, dict) or "total" not in loss:
                raise MetricsError(f"{where}: 'loss' must be an object with at least 'total'")
            for key in loss:
                _number(loss, key, f"{where}: loss", finite=False)
            train.append(record)
        elif record.get("kind") == "val":
            if not isinstance(record.get("split"), str):
                raise MetricsError(f"{where}: 'split' must be a string")
            for key in ("frames", *AP_KEYS):
                _number(record, key, where)
            val.append(record)
        else:
            ignored += 1
    return TrainingMetrics(train, val, ignored)


def _binned(x: np.ndarray, y: np.ndarray, max_points: int) -> tuple[np.ndarray, np.ndarray]:
    """x and y averaged over equal consecutive runs so that at most ``max_points`` remain (NaN-aware)."""
    if len(x) <= max_points:
        return x, y
    edges = np.linspace(0, len(x), max_points + 1).astype(int)
    xs = np.array([x[a:b].mean() for a, b in zip(edges[:-1], edges[1:])])
    with np.errstate(invalid="ignore"):
        ys = np.array([np.nanmean(y[a:b]) if np.isfinite(y[a:b]).any() else np.nan
                       for a, b in zip(edges[:-1], edges[1:])])
    return xs, ys


def _plottable(values: np.ndarray) -> list:
    return [round(float(v), 6) if math.isfinite(v) else None for v in values]


def _loss_figure(train: list[dict]):
    import plotly.graph_objects as go

    steps = np.array([r["step"] for r in train], dtype=np.float64)
    terms = list(dict.fromkeys(k for r in train for k in r["loss"]))
    fig = go.Figure()
    positive = True
    for term in terms:
        y = np.array([r["loss"].get(term, np.nan) for r in train], dtype=np.float64)
        x, y = _binned(steps, y, MAX_CURVE_POINTS)
        positive &= bool(np.all(y[np.isfinite(y)] > 0))
        fig.add_trace(go.Scatter(x=np.round(x, 1), y=_plottable(y), mode="lines", name=term,
                                 line={"width": 3 if term == "total" else 1.5}))
    fig.update_xaxes(title_text="step")
    fig.update_yaxes(title_text="loss" + (" (log scale)" if positive else ""), type="log" if positive else "linear")
    return fig


def _lr_figure(train: list[dict]):
    import plotly.graph_objects as go

    steps = np.array([r["step"] for r in train], dtype=np.float64)
    lr = np.array([r["lr"] for r in train], dtype=np.float64)
    x, y = _binned(steps, lr, MAX_CURVE_POINTS)
    fig = go.Figure(go.Scatter(x=np.round(x, 1), y=_plottable(y), mode="lines", name="learning rate"))
    fig.update_xaxes(title_text="step")
    fig.update_yaxes(title_text="learning rate", type="log" if np.all(lr > 0) else "linear")
    return fig


def _ap_figure(val: list[dict]):
    import plotly.graph_objects as go

    fig = go.Figure()
    dashes = {"AP": "solid", "AP0.8": "dash", "AP0.4": "dot"}
    for split in dict.fromkeys(r["split"] for r in val):
        records = [r for r in val if r["split"] == split]
        for key in AP_KEYS:
            fig.add_trace(go.Scatter(x=[r["step"] for r in records], y=[r[key] for r in records],
                                     mode="lines+markers", name=f"{split} {key}", legendgroup=split,
                                     line={"dash": dashes[key]}))
    fig.update_xaxes(title_text="step")
    fig.update_yaxes(title_text="AP [%]", rangemode="tozero")
    return fig


def _facts(metrics: TrainingMetrics) -> list[tuple[str, str]]:
    rows = []
    if metrics.train:
        last = metrics.train[-1]
        bad = [r["step"] for r in metrics.train if not all(math.isfinite(v) for v in r["loss"].values())]
        rows += [
            ("steps", f"{last['step']} (epoch {last['epoch']})"),
            ("wall time", format_seconds(max(r["wall_s"] for r in metrics.train + metrics.val))),
            ("last learning rate", f"{last['lr']:.3g}"),
            ("last total loss", f"{last['loss']['total']:.4g}"),
        ]
        if bad:
            rows.append(("non-finite losses", f"{len(bad)} steps, the first at step {bad[0]}"))
    for split in dict.fromkeys(r["split"] for r in metrics.val):
        records = [r for r in metrics.val if r["split"] == split]
        best = max(records, key=lambda r: r["AP"])
        rows.append((f"best AP on {split}", f"{best['AP']:.2f} (AP0.8 {best['AP0.8']:.2f}, AP0.4 {best['AP0.4']:.2f})"
                                            f" at step {best['step']}, {best['frames']} frames"))
        rows.append((f"last AP on {split}", f"{records[-1]['AP']:.2f} at step {records[-1]['step']}"))
    if metrics.ignored:
        rows.append(("other records", f"{metrics.ignored} of other kinds (not shown)"))
    return rows


def write_training_report(out_dir: Path) -> Path:
    """Write ``out_dir/report.html`` from ``out_dir/metrics.jsonl`` (atomic) and return its path.

    Raises:
        MetricsError: ``metrics.jsonl`` is missing or malformed.
        OSError: the page could not be written (no temporary file is left).
    """
    out_dir = Path(out_dir)
    metrics = read_metrics(out_dir / METRICS_FILE)
    page = Page(f"crossgrasp training {out_dir.name}")
    page.add(f"<h1>Training run {esc(out_dir.name)}</h1>")
    facts = _facts(metrics)
    page.add(table(facts) if facts else "<p class='note'>No records yet.</p>")
    if metrics.train:
        page.add("<h2>Loss per term</h2>")
        page.add_figure(_loss_figure(metrics.train), height_px=460, label="loss per term")
        page.add("<h2>Learning rate</h2>")
        page.add_figure(_lr_figure(metrics.train), height_px=260, label="learning rate")
    if metrics.val:
        page.add("<h2>AP per split</h2>")
        page.add_figure(_ap_figure(metrics.val), height_px=380, label="AP per split")
    for path in [out_dir / CONFIG_FILE, *sorted(out_dir.glob(MODEL_CARD_GLOB))]:
        if path.is_file():
            try:
                text = path.read_text(encoding="utf-8")
            except (OSError, UnicodeDecodeError) as exc:
                text = f"(cannot read: {exc})"
            page.add(f"<h2>{esc(path.name)}</h2><pre>{esc(text)}</pre>")
    return page.write(out_dir / REPORT_FILE)
