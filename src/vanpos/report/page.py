"""A self-contained HTML report page: tables, text and interactive plots, nothing fetched to open it.

The plots are drawn by plotly.js (zoom, pan, hover; MIT licence), whose bundle the ``plotly`` package
ships: its JavaScript is written into the page, so the page opens offline and can be mailed as one
file. The package's Python side is never imported (it is slow to import and not needed: the figures are
plain plotly.js JSON built here). Without ``plotly`` installed the page keeps its tables and says why
it has no plots.

Numbers go into the page rounded to the precision a plot can show (:func:`numbers`); a curve holds at
most a few thousand points (the callers thin theirs), so a page is the ~4.8 MB of the bundle plus its data.
"""

import html
import json
import math
import re
import secrets
from importlib.util import find_spec
from pathlib import Path

import numpy as np

from vanpos.io.atomic import atomic_open

STYLE = ("body{font-family:system-ui,sans-serif;max-width:1400px;margin:auto;padding:0 12px;color:#222}"
         "pre{background:#f4f4f4;padding:8px;overflow-x:auto}td,th{padding:2px 8px;text-align:right}"
         "th{background:#eee}table{border-collapse:collapse;margin:6px 0}td.l,th.l{text-align:left}"
         ".plot{width:100%;height:460px}.tall{height:720px}.note{color:#555;font-size:90%}"
         ".good{color:#060;font-size:120%}.bad{color:#a00;font-size:120%}img{max-width:100%}"
         "dl dt{font-weight:bold;float:left;clear:left;width:13em}dl dd{margin-left:14em}")

SIGNIFICANT = 7
"""Significant digits a plotted number keeps relative to the largest magnitude of its array."""


def plotly_js():
    """The plotly.js bundle as text, or None when the ``plotly`` package is not installed."""
    spec = find_spec("plotly")
    if spec is None or not spec.submodule_search_locations:
        return None
    path = Path(next(iter(spec.submodule_search_locations))) / "package_data" / "plotly.min.js"
    return path.read_text(encoding="utf-8") if path.is_file() else None


class Series:
    """A plotted series already written as a JSON array (:func:`numbers`): the page takes the text as it is,
    instead of Python's encoder writing its numbers one by one. Compares equal to the list it holds."""

    __slots__ = ("json",)

    def __init__(self, text):
        self.json = text

    def tolist(self):
        """The numbers as JSON reads them (None for a gap)."""
        return json.loads(self.json)

    def __len__(self):
        return len(self.tolist())

    def __eq__(self, other):
        return self.tolist() == (other.tolist() if isinstance(other, Series) else list(other))

    def __repr__(self):
        return f"Series({self.json[:60]}{'...' if len(self.json) > 60 else ''})"


def numbers(values, significant=SIGNIFICANT):
    """``values`` as a JSON array (:class:`Series`) rounded to ``significant`` digits of its largest
    magnitude, trailing zeros dropped; NaN and inf become null (a gap in a plotted line). Printed as
    ``printf``'s ``%.Nf`` prints: by the compiled fixed-point formatter
    (:func:`vanpos.io.fixed_text.format_rows`) where it is at hand without a start of numba's
    (:meth:`vanpos.numba_cache.Compiled.at_hand`: a run's report), else by Python, number by number (a batch's
    page, whose process would otherwise start numba for it: 0.4 s); the text is the same."""
    a = np.asarray(values, dtype=float).ravel()
    finite = np.isfinite(a)
    if not np.any(finite):
        return Series("[" + ",".join(["null"] * a.size) + "]")
    top = float(np.max(np.abs(a[finite])))
    decimals = significant - 1 - (math.floor(math.log10(top)) if top > 0 else 0)
    if decimals < 0:
        a = np.round(a, decimals)
    d = max(decimals, 0)
    from vanpos.io.fixed_text import format_rows

    args = (a[None, :], np.full(a.size, d, np.int64), ord(","), np.empty(a.size * (d + 19) + 1, np.uint8), True)
    function = format_rows.at_hand(args)
    if function is not None:
        buf = args[3]
        used = function(*args)
        if used >= 0:  # else a magnitude beyond it: Python's, below
            text = bytes(memoryview(buf)[:used])
            if not finite.all():
                text = text.replace(b"-inf", b"null").replace(b"inf", b"null").replace(b"nan", b"null")
            return Series("[" + text[:-1].decode("ascii") + "]")
    return Series("[" + ",".join(_fixed_text(x, d) if math.isfinite(x) else "null" for x in a.tolist()) + "]")


def _fixed_text(x, decimals):
    """``"%.Nf" % x`` without trailing zero decimals or a bare point (what ``format_rows`` prints with trim)."""
    text = "%.*f" % (decimals, x)
    return text.rstrip("0").rstrip(".") if decimals else text


def line(x, y, name, **style):
    """A plotly line trace."""
    return {"type": "scatter", "mode": "lines", "x": numbers(x), "y": numbers(y), "name": name, **style}


def markers(x, y, name, **style):
    """A plotly marker trace."""
    return {"type": "scatter", "mode": "markers", "x": numbers(x), "y": numbers(y), "name": name, **style}


def band(x, low, high, name, colour="rgba(128,128,128,0.25)", **style):
    """A filled band between ``low`` and ``high`` (two traces: the lower edge, then the upper filled to it)."""
    edge = {"type": "scatter", "mode": "lines", "x": numbers(x), "line": {"width": 0}, "hoverinfo": "skip",
            "showlegend": False, "legendgroup": name}
    return [{**edge, "y": numbers(low), "name": name + " low"},
            {**edge, "y": numbers(high), "name": name, "fill": "tonexty", "fillcolor": colour, "showlegend": True,
             **style}]


def shade(periods, colour="rgba(255,140,0,0.15)"):
    """Layout shapes shading the x ranges ``periods`` [(start, end)] over the whole height of every plot."""
    return [{"type": "rect", "xref": "x", "yref": "paper", "x0": float(a), "x1": float(b), "y0": 0, "y1": 1,
             "fillcolor": colour, "line": {"width": 0}, "layer": "below"} for a, b in periods]


def _titles(layout):
    """``layout`` with every plain-text title (the figure's, its axes') as plotly.js 3 wants it: {"text": ...}."""
    out = dict(layout)
    for key, value in layout.items():
        if key == "title" and isinstance(value, str):
            out[key] = {"text": value}
        elif key.startswith(("xaxis", "yaxis")) and isinstance(value, dict) and isinstance(value.get("title"), str):
            out[key] = {**value, "title": {"text": value["title"]}}
    return out


def _finite(value, place=None):
    """``value`` with every non-finite float (anywhere in its lists and dicts) made None: JSON has no NaN;
    each :class:`Series` replaced by ``place(series)`` (or its list, without ``place``)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Series):
        return value.tolist() if place is None else place(value)
    if isinstance(value, dict):
        return {k: _finite(v, place) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        try:  # a plot's series of numbers, all finite: as it is, checked at C speed
            if all(map(math.isfinite, value)):
                return value
        except (TypeError, OverflowError):  # not all numbers (or an int beyond a float): element by element
            pass
        return [_finite(v, place) for v in value]
    if isinstance(value, np.generic):
        return _finite(value.item())
    return value


def _json(value):
    """``value`` as JSON for a page's script: NaN and inf null (:func:`_finite`), each :class:`Series` as its
    own text."""
    texts = []
    token = secrets.token_hex(8)

    def place(series):
        texts.append(series.json)
        return f"{token}-{len(texts) - 1}"

    text = json.dumps(_finite(value, place), separators=(",", ":"), allow_nan=False, default=_plain)
    if texts:
        text = re.sub(f'"{token}-([0-9]+)"', lambda m: texts[int(m.group(1))], text)
    return text.replace("</", "<\\/")  # "</" inside a <script> would end it


def _plain(value):
    """A numpy scalar left in a list of finite numbers, as the Python number JSON knows."""
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


class Page:
    """An HTML page assembled part by part, written in one go (atomically) by :meth:`write`."""

    def __init__(self, title):
        self.title = title
        self.parts = [f"<h1>{html.escape(title)}</h1>"]
        self.figures = []

    def heading(self, text, level=2):
        """A section heading (``level`` 2) or sub-heading (3)."""
        self.parts.append(f"<h{level}>{html.escape(text)}</h{level}>")

    def text(self, text, cls=None):
        """A paragraph of plain text (escaped)."""
        self.parts.append(f"<p{'' if cls is None else f' class={cls!r}'}>{html.escape(text)}</p>")

    def raw(self, markup):
        """Markup written as it is (the caller escapes what it holds)."""
        self.parts.append(markup)

    def pre(self, text):
        """Preformatted text (a printed table)."""
        self.parts.append(f"<pre>{html.escape(text)}</pre>")

    def definitions(self, items):
        """A list of terms and their explanations [(term, explanation)]."""
        self.parts.append("<dl>" + "".join(f"<dt>{html.escape(t)}</dt><dd>{html.escape(d)}</dd>" for t, d in items)
                          + "</dl>")

    def table(self, header, rows, left=1):
        """A table: ``header`` cells, ``rows`` of cells (str or numbers; None empty); the first ``left``
        columns are left-aligned."""
        def cells(values, tag):
            return "".join(f"<{tag}{' class=l' if i < left else ''}>{'' if v is None else html.escape(str(v))}</{tag}>"
                           for i, v in enumerate(values))
        self.parts.append("<table><tr>" + cells(header, "th") + "</tr>"
                          + "".join("<tr>" + cells(r, "td") + "</tr>" for r in rows) + "</table>")

    def figure(self, traces, layout, caption=None, tall=False):
        """An interactive plot of plotly ``traces`` with ``layout``; ``caption`` is text under it."""
        fid = f"figure-{len(self.figures) + 1}"
        layout = _titles(layout)
        layout = {"margin": {"l": 70, "r": 20, "t": 40, "b": 50}, "hovermode": "closest",
                  "legend": {"orientation": "h", "y": -0.15}, **layout}
        self.figures.append((fid, traces, layout))
        self.parts.append(f"<div id='{fid}' class='plot{' tall' if tall else ''}'></div>")
        if caption:
            self.text(caption, "note")

    def html(self):
        """The whole page as text."""
        js = plotly_js() if self.figures else None
        head = ["<!doctype html><html lang='en'><head><meta charset='utf-8'>",
                "<meta name='viewport' content='width=device-width,initial-scale=1'>",
                f"<title>{html.escape(self.title)}</title><style>{STYLE}</style>"]
        body = list(self.parts)
        if self.figures and js is None:
            body.insert(1, "<p class='bad'>No interactive plots: they need the plotly package "
                           "(pip install 'vanpos[plot]').</p>")
        tail = []
        if js is not None:
            head.append(f"<script>{js}</script>")
            calls = ",".join(f"Plotly.newPlot({_json(fid)},{_json(traces)},{_json(layout)},"
                             "{responsive:true,displaylogo:false})" for fid, traces, layout in self.figures)
            # the page says when every plot is drawn (a browser test waits for it)
            tail.append(f"<script>Promise.all([{calls}]).then(function(){{document.body.dataset.plots='drawn'}},"
                        "function(e){document.body.dataset.plots='failed';console.error(e)});</script>")
        return "\n".join(head + ["</head><body>"] + body + tail + ["</body></html>"])

    def write(self, path):
        """Write the page to ``path`` atomically."""
        text = self.html()
        with atomic_open(path) as handle:
            handle.write(text)
