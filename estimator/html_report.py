"""Self-contained HTML report pages: one page frame, compressed images, colour bars, tables and
interactive plotly figures that need no network access when opened.

Used by the run report (``robot_app.report``), the calibration report (``calibration.report``) and
the training page (``estimator.training_report``).

plotly.js is embedded once per page, gzip-compressed and base64-encoded, and unpacked in the browser
with the standard ``DecompressionStream`` (Chromium 80+, Firefox 113+, Safari 16.4+).  The bundle is
plotly.js's gl3d partial bundle (``scatter`` and the 3D traces; npm package
``plotly.js-gl3d-dist-min`` of the same version as the plotly.js inside the Python package, which
``make setup`` puts at ``<venv>/share/crossgrasp/plotly-gl3d.min.js``): 1.75 MB, 0.74 MB embedded.
Without it the Python package's full bundle is embedded instead (4.8 MB, 2.0 MB embedded), with a
warning.  Figures are plotly JSON (numpy arrays as typed base64) that render when they scroll into
view and are released when far from it, so a long run never holds more WebGL contexts than the
browser allows.  Each plot ``div`` gets ``data-state="rendered"`` (or ``"error"``) for tests.

Example:
    >>> page = Page("Training run")                               # doctest: +SKIP
    >>> page.add(table([("steps", "1200")]))                       # doctest: +SKIP
    >>> page.add_figure(go.Figure(go.Scatter(x=steps, y=loss)))    # doctest: +SKIP
    >>> page.write(out_dir / "report.html")                        # doctest: +SKIP
"""

from __future__ import annotations

import base64
import functools
import gzip
import html
import json
import logging
import math
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from estimator.io import atomic_write_text

__all__ = [
    "GL3D_BUNDLE",
    "ColorScale",
    "Page",
    "esc",
    "format_seconds",
    "gl3d_bundle_path",
    "image_tag",
    "table",
]

log = logging.getLogger(__name__)

GL3D_BUNDLE = "plotly-gl3d.min.js"

_CSS = """
body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;margin:1.2em auto;max-width:1500px;padding:0 1em;
color:#222;line-height:1.35}
h1{font-size:1.6em;margin-bottom:.2em}h2{font-size:1.25em;margin-top:1.6em;border-bottom:1px solid #ddd}
h3{font-size:1.05em;margin:.8em 0 .3em}
table{border-collapse:collapse;margin:.4em 0;font-size:.92em}
td,th{border:1px solid #d4d4d4;padding:3px 8px;text-align:left;vertical-align:top}
th{background:#f4f4f4;font-weight:600}td.num{text-align:right;font-variant-numeric:tabular-nums}
tr.chosen td{background:#eaf7ea}
figure{margin:0;display:inline-block;vertical-align:top}
figcaption{font-size:.85em;color:#555;max-width:100%;margin-top:2px}
.views{display:grid;grid-template-columns:repeat(auto-fill,minmax(300px,1fr));gap:10px}
.views img{width:100%;height:auto;display:block}
.thumbs{display:grid;grid-template-columns:repeat(auto-fill,minmax(220px,1fr));gap:8px}
.thumbs img{width:100%;height:auto;display:block}
.bar{height:12px;width:100%;margin-top:3px}.barlabels{display:flex;justify-content:space-between;font-size:.8em}
.plot{width:100%;min-height:120px;border:1px solid #eee}
.note{color:#8a5a00;background:#fff6e0;padding:4px 8px;border-radius:3px}
.bad{color:#a00}.good{color:#060}
pre{background:#f7f7f7;padding:6px;overflow:auto;font-size:.85em;max-height:30em}
.facts{display:flex;flex-wrap:wrap;gap:1.5em;align-items:flex-start}
"""

# Unpacks plotly.js, then renders each plot when it comes near the viewport and purges it when it is
# far away (a browser keeps only ~16 WebGL contexts alive).
_RUNTIME_JS = """
(async function () {
  const plots = Array.from(document.querySelectorAll('div.plot'));
  const fail = (div, message) => { div.dataset.state = 'error'; div.textContent = message; };
  try {
    const packed = atob(document.getElementById('plotly-gz').textContent.trim());
    const bytes = new Uint8Array(packed.length);
    for (let i = 0; i < packed.length; i++) bytes[i] = packed.charCodeAt(i);
    const stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream('gzip'));
    const code = await new Response(stream).text();
    const script = document.createElement('script');
    script.textContent = code;
    document.head.appendChild(script);
  } catch (err) {
    plots.forEach(div => fail(div, 'This browser cannot unpack the embedded plotly.js (' + err + '): ' +
                                   'open the report in a current Chromium, Firefox or Safari.'));
    return;
  }
  const render = div => {
    if (div.dataset.state === 'rendered' || div.dataset.state === 'rendering') return;
    div.dataset.state = 'rendering';
    const spec = JSON.parse(document.getElementById(div.dataset.spec).textContent);
    Plotly.newPlot(div, spec.data, spec.layout, spec.config)
      .then(() => { div.dataset.state = 'rendered'; })
      .catch(err => fail(div, 'plot failed: ' + err));
  };
  const release = div => {
    if (div.dataset.state !== 'rendered') return;
    Plotly.purge(div);
    div.dataset.state = 'released';
  };
  const near = new IntersectionObserver(entries => entries.forEach(e => { if (e.isIntersecting) render(e.target); }),
                                        {rootMargin: '400px 0px'});
  const far = new IntersectionObserver(entries => entries.forEach(e => { if (!e.isIntersecting) release(e.target); }),
                                       {rootMargin: '2500px 0px'});
  plots.forEach(div => { near.observe(div); far.observe(div); });
})();
"""


def esc(value: object) -> str:
    """HTML-escaped ``str(value)``."""
    return html.escape(str(value), quote=True)


def format_seconds(seconds: float | None) -> str:
    """A duration for people: ``0.42 s``, ``12.3 s``, ``4 min 05 s``, ``2 h 07 min``; ``n/a`` for None/NaN."""
    if seconds is None or not math.isfinite(seconds):
        return "n/a"
    if seconds < 10:
        return f"{seconds:.2f} s"
    if seconds < 60:
        return f"{seconds:.1f} s"
    if seconds < 3600:
        minutes, rest = divmod(round(seconds), 60)
        return f"{minutes} min {rest:02d} s"
    hours, minutes = divmod(round(seconds / 60), 60)
    return f"{hours} h {minutes:02d} min"


def table(rows: Iterable[Sequence[object]], header: Sequence[str] | None = None, *,
          row_classes: Sequence[str] | None = None, raw: bool = False) -> str:
    """An HTML table; a row of two cells with no header is a "name: value" row (name as ``th``).

    Cells are escaped unless ``raw`` (the caller built them as HTML); numbers are right-aligned.
    """
    parts = ["<table>"]
    if header is not None:
        parts.append("<tr>" + "".join(f"<th>{esc(h)}</th>" for h in header) + "</tr>")
    for i, row in enumerate(rows):
        cls = f" class='{esc(row_classes[i])}'" if row_classes and row_classes[i] else ""
        cells = []
        for j, cell in enumerate(row):
            text = str(cell) if raw else esc(cell)
            if header is None and len(row) == 2 and j == 0:
                cells.append(f"<th>{text}</th>")
            else:
                num = isinstance(cell, (int, float)) and not isinstance(cell, bool)
                cells.append(f"<td class='num'>{text}</td>" if num else f"<td>{text}</td>")
        parts.append(f"<tr{cls}>" + "".join(cells) + "</tr>")
    parts.append("</table>")
    return "".join(parts)


def image_tag(image_rgb: NDArray[np.uint8], alt: str, *, max_width_px: int | None = None, quality: int = 80) -> str:
    """``<img>`` with the (H, W, 3) uint8 RGB image inline as WebP (lossy, ``quality`` 1-100).

    Images wider than ``max_width_px`` are scaled down first (area interpolation).
    """
    img = np.asarray(image_rgb)
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"image_tag needs an (H, W, 3) uint8 RGB image, got {img.dtype} {img.shape}")
    if max_width_px is not None and img.shape[1] > max_width_px:
        h = max(1, round(img.shape[0] * max_width_px / img.shape[1]))
        img = cv2.resize(img, (max_width_px, h), interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".webp", cv2.cvtColor(img, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_WEBP_QUALITY, quality])
    if not ok:
        raise RuntimeError("WebP encoding failed")
    uri = "data:image/webp;base64," + base64.b64encode(buf.tobytes()).decode()
    return f"<img src='{uri}' alt='{esc(alt)}' width='{img.shape[1]}' height='{img.shape[0]}'>"


class ColorScale:
    """A value range mapped onto OpenCV's turbo colour map, low values red, high values blue.

    ``apply`` colours an image, ``bar`` draws the matching colour bar with its unit, so the two agree.
    """

    def __init__(self, lo: float, hi: float) -> None:
        if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
            raise ValueError(f"ColorScale needs finite lo < hi, got {lo}, {hi}")
        self.lo, self.hi = float(lo), float(hi)

    @classmethod
    def of(cls, values: NDArray, valid: NDArray[np.bool_], percentiles: tuple[float, float] = (1.0, 99.0),
           min_span: float = 1e-3) -> ColorScale:
        """The scale spanning the given percentiles of ``values[valid]`` (at least ``min_span`` wide)."""
        v = np.asarray(values)[valid]
        lo, hi = (float(x) for x in np.percentile(v, percentiles)) if v.size else (0.0, 1.0)
        if hi - lo < min_span:
            mid = (lo + hi) / 2
            lo, hi = mid - min_span / 2, mid + min_span / 2
        return cls(lo, hi)

    def _codes(self, values: NDArray) -> NDArray[np.uint8]:
        norm = np.clip((np.asarray(values, dtype=np.float64) - self.lo) / (self.hi - self.lo), 0.0, 1.0)
        return np.round(255 * (1.0 - norm)).astype(np.uint8)

    def apply(self, values: NDArray, valid: NDArray[np.bool_] | None = None) -> NDArray[np.uint8]:
        """(H, W, 3) uint8 RGB of the (H, W) ``values``; pixels not ``valid`` are black."""
        codes = self._codes(np.nan_to_num(values, nan=self.hi, posinf=self.hi, neginf=self.lo))
        rgb = cv2.cvtColor(cv2.applyColorMap(codes, cv2.COLORMAP_TURBO), cv2.COLOR_BGR2RGB)
        if valid is not None:
            rgb[~valid] = 0
        return rgb

    def bar(self, unit: str, ticks: int = 5, digits: int = 2) -> str:
        """A horizontal colour bar (CSS gradient of the same map) with ``ticks`` labels in ``unit``."""
        stops = np.linspace(self.lo, self.hi, 11)
        colours = self.apply(stops[None, :])[0]
        gradient = ", ".join(f"rgb({r},{g},{b})" for r, g, b in colours.tolist())
        labels = "".join(f"<span>{v:.{digits}f}</span>" for v in np.linspace(self.lo, self.hi, ticks))
        return (f"<div class='bar' style='background:linear-gradient(to right, {gradient})'></div>"
                f"<div class='barlabels'>{labels}</div><div class='barlabels'><span></span>"
                f"<span>{esc(unit)}</span><span></span></div>")


def gl3d_bundle_path() -> Path:
    """Where ``make setup`` puts plotly.js's gl3d partial bundle: ``<sys.prefix>/share/crossgrasp/``."""
    return Path(sys.prefix) / "share" / "crossgrasp" / GL3D_BUNDLE


@functools.cache
def _plotly_js_packed() -> str:
    """base64 of gzip of plotly.js (module docstring: the gl3d bundle, else the full one)."""
    from plotly.offline import get_plotlyjs, get_plotlyjs_version

    version = get_plotlyjs_version()
    path = gl3d_bundle_path()
    code = None
    if path.is_file():
        code = path.read_text(encoding="utf-8")
        if f" v{version}\n" not in code[:300]:
            log.warning("%s is not plotly.js %s (the Python package's version): embedding the full bundle; "
                        "rerun make setup", path, version)
            code = None
    else:
        log.warning("%s not found (make setup installs it with npm): embedding plotly's full bundle, "
                    "about 1.2 MB more per report", path)
    if code is None:
        code = get_plotlyjs()
    return base64.b64encode(gzip.compress(code.encode("utf-8"), compresslevel=9, mtime=0)).decode("ascii")


def _script_json(value: object) -> str:
    """JSON that is safe inside ``<script type="application/json">`` (no ``</`` sequence)."""
    text = value if isinstance(value, str) else json.dumps(value)
    return text.replace("</", "<\\/")


class Page:
    """An HTML page built from parts; plotly.js is embedded once if any figure was added."""

    def __init__(self, title: str) -> None:
        self.title = title
        self._parts: list[str] = []
        self._figures = 0

    def add(self, fragment: str) -> None:
        """Append raw HTML (escape any text in it with :func:`esc`)."""
        self._parts.append(fragment)

    def add_figure(self, figure, *, height_px: int = 420, label: str = "") -> None:
        """Append a plotly ``go.Figure`` (rendered in the browser when scrolled into view).

        Its template is dropped (plotly.js defaults, and a few kB less per figure), margins are set
        unless the figure sets its own; ``label`` becomes the div's ``aria-label``.
        """
        figure.update_layout(template=None, height=height_px)
        if not figure.layout.margin.to_plotly_json():
            figure.update_layout(margin={"l": 50, "r": 20, "t": 40, "b": 45})
        spec = json.loads(figure.to_json())
        spec["config"] = {"displaylogo": False, "responsive": True}
        spec_id = f"figure-spec-{self._figures}"
        self._figures += 1
        self._parts.append(
            f"<div class='plot' data-spec='{spec_id}' aria-label='{esc(label)}' style='height:{height_px}px'></div>"
            f"<script type='application/json' id='{spec_id}'>{_script_json(json.dumps(spec, separators=(',', ':')))}"
            "</script>")

    def render(self) -> str:
        """The whole document."""
        head = ["<!doctype html><html lang='en'><head><meta charset='utf-8'>",
                "<meta name='viewport' content='width=device-width, initial-scale=1'>",
                f"<title>{esc(self.title)}</title><style>{_CSS}</style></head><body>"]
        tail = []
        if self._figures:
            tail = [f"<script type='application/octet-stream' id='plotly-gz'>{_plotly_js_packed()}</script>",
                    f"<script>{_RUNTIME_JS}</script>"]
        return "\n".join([*head, *self._parts, *tail, "</body></html>"])

    def write(self, path: Path) -> Path:
        """Write the page to ``path`` atomically (``estimator.io.atomic_write``; no temporary file is
        left on failure) and return ``path``.

        Raises:
            OSError: the page could not be written (disk full, read-only folder, ...).
        """
        return atomic_write_text(Path(path), self.render())
