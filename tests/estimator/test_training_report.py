"""The training page from a synthetic metrics.jsonl: curves per loss term, AP per split, config, errors."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from estimator.training_report import MAX_CURVE_POINTS, MetricsError, write_training_report
from tests.report_helpers import figure_specs, text_of, values

TERMS = ("total", "objectness", "graspness", "view", "score", "width", "consistency", "distinction")


def loss_at(step: int, k: int) -> float:
    """Term k decays from 2^-k with its own rate: curves spanning decades (a log axis is sensible)."""
    return 2.0 ** -k * math.exp(-step / (800.0 + 100 * k)) + 1e-3


def write_metrics(out, steps: int = 3000, splits=("val", "test_seen"), torn: bool = True) -> dict:
    """metrics.jsonl as grasp-train writes it; returns the best AP per split."""
    lines, best = [], {}
    for step in range(steps):
        lines.append({"kind": "train", "step": step, "epoch": step // 600, "wall_s": 0.1 * step,
                      "lr": 1e-3 * 0.5 ** (step // 1000),
                      "loss": {t: loss_at(step, k) for k, t in enumerate(TERMS)}})
        if step % 500 == 499:
            for s, split in enumerate(splits):
                ap = 10.0 + step / 100 - 3 * s - (8.0 if step == steps - 1 else 0.0)  # the last one drops
                lines.append({"kind": "val", "step": step, "epoch": step // 600, "wall_s": 0.1 * step,
                              "split": split, "frames": 32, "AP": ap, "AP0.8": ap + 2, "AP0.4": ap - 2})
                best[split] = max(best.get(split, (-1.0, 0)), (ap, step))
    text = "".join(json.dumps(r) + "\n" for r in lines)
    (out / "metrics.jsonl").write_text(text + ('{"kind": "train", "st' if torn else ""))
    return best


def test_training_page_shows_loss_terms_ap_per_split_and_the_config(tmp_path):
    best = write_metrics(tmp_path)
    (tmp_path / "config.yaml").write_text("model:\n  fusion: post  # <cross-view>\n")
    (tmp_path / "model_card.md").write_text("Trained on the cpu preset.\n")
    path = write_training_report(tmp_path)
    assert path == tmp_path / "report.html"
    page = path.read_text()
    text = text_of(page)
    assert "steps 2999 (epoch 4)" in text and "wall time 5 min 00 s" in text
    for split, (ap, step) in best.items():
        assert f"best AP on {split} {ap:.2f} (AP0.8 {ap + 2:.2f}, AP0.4 {ap - 2:.2f}) at step {step}, 32 frames" in text
    assert "last AP on val 31.99 at step 2999" in text
    assert "fusion: post  # &lt;cross-view&gt;" in page and "Trained on the cpu preset." in text

    loss, lr, ap = figure_specs(page)
    assert [t["name"] for t in loss["data"]] == list(TERMS)
    assert loss["layout"]["yaxis"]["type"] == "log"
    total = loss["data"][0]
    x, y = values(total["x"]), values(total["y"])
    assert len(x) == MAX_CURVE_POINTS  # 3000 steps averaged down
    edges = np.linspace(0, 3000, MAX_CURVE_POINTS + 1).astype(int)
    first = np.mean([loss_at(s, 0) for s in range(edges[0], edges[1])])
    assert y[0] == pytest.approx(first, rel=1e-5) and y[-1] == pytest.approx(loss_at(2999, 0), rel=1e-3)
    assert lr["layout"]["yaxis"]["type"] == "log"
    assert [t["name"] for t in ap["data"]] == [f"{s} {k}" for s in ("val", "test_seen") for k in ("AP", "AP0.8",
                                                                                                   "AP0.4")]
    assert values(ap["data"][0]["x"]).tolist() == [499, 999, 1499, 1999, 2499, 2999]
    assert page.count("id='plotly-gz'") == 1


def test_diverged_and_signed_losses_are_shown_honestly(tmp_path):
    records = [{"kind": "train", "step": s, "epoch": 0, "wall_s": s, "lr": 0.0 if s == 0 else 1e-3,
                "loss": {"total": float("nan") if s == 7 else 1.0 / (s + 1), "consistency": -0.1 * s}}
               for s in range(10)]
    (tmp_path / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
    page = write_training_report(tmp_path).read_text()
    assert "non-finite losses 1 steps, the first at step 7" in text_of(page)
    loss, lr = figure_specs(page)  # no validation yet: no AP figure
    assert loss["layout"]["yaxis"]["type"] == "linear"  # a negative term: no log axis
    assert lr["layout"]["yaxis"]["type"] == "linear"  # lr 0 at step 0
    assert np.isnan(values(loss["data"][0]["y"])[7])  # a gap, not a made-up value


@pytest.mark.parametrize(("content", "message"), [
    (None, "metrics.jsonl: missing"),
    ('{"kind": "train"}\n', "line 1: 'step' must be a number"),
    ('{"kind": "val", "step": 1, "epoch": 0, "wall_s": 1.0, "split": "val", "frames": 3, "AP": 1, "AP0.8": 2}\n',
     "line 1: 'AP0.4' must be a number"),
    ('{"kind": "train", "step": 0, "epoch": 0, "wall_s": 0, "lr": 1, "loss": {"total": 1}}\nnot json\n{}\n',
     "line 2: not JSON"),
    ('{"kind": "train", "step": 0, "epoch": 0, "wall_s": 0, "lr": 1, "loss": {"view": 1}}\n',
     "line 1: 'loss' must be an object with at least 'total'"),
    ('[1, 2]\n', "line 1: expected an object"),
])
def test_malformed_metrics_name_the_file_and_line(tmp_path, content, message):
    if content is not None:
        (tmp_path / "metrics.jsonl").write_text(content)
    with pytest.raises(MetricsError, match=message):
        write_training_report(tmp_path)
    assert not (tmp_path / "report.html").exists()
