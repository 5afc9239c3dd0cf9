"""HTML building blocks of the report: one self-contained page (inline CSS, images as ``data:`` URIs),
every text escaped."""

from __future__ import annotations

import base64
import html
import json
import math
from collections.abc import Iterable, Mapping, Sequence

__all__ = ["CSS", "esc", "fmt", "table", "image", "section", "note", "page"]

CSS = """
body { font-family: -apple-system, "Segoe UI", Helvetica, Arial, sans-serif; margin: 0 auto; padding: 12px 20px;
       max-width: 1240px; color: #222; background: #fff; font-size: 14px; }
h1 { font-size: 22px; margin: 8px 0 4px 0; }
h2 { font-size: 17px; margin: 22px 0 6px 0; padding-bottom: 3px; border-bottom: 1px solid #ccc; }
h3 { font-size: 14px; margin: 12px 0 4px 0; }
p.meta, p.note { color: #555; margin: 4px 0; }
p.note { font-style: italic; }
table { border-collapse: collapse; margin: 6px 0 10px 0; }
th, td { border: 1px solid #ddd; padding: 3px 9px; text-align: left; }
th { background: #f2f2f2; font-weight: 600; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
img.fig { display: block; max-width: 100%; height: auto; margin: 6px 0; }
img.overlay { display: block; max-width: 100%; height: auto; margin: 4px 0; }
code { font-size: 12px; }
"""


def esc(text) -> str:
    return html.escape(str(text), quote=True)


def fmt(value, digits: int = 2, unit: str = "") -> str:
    """A number for display: ``digits`` decimals, '-' for None / NaN; other values as text."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (int,)) and not isinstance(value, bool):
        return f"{value}{unit}"
    try:
        x = float(value)
    except (TypeError, ValueError):
        return str(value)
    if not math.isfinite(x):
        return "-"
    return f"{x:.{digits}f}{unit}"


def _is_num(value) -> bool:
    if isinstance(value, bool) or value is None:
        return False
    try:
        float(value)
    except (TypeError, ValueError):
        return False
    return True


def table(header: Sequence[str], rows: Iterable[Sequence], *, digits: int = 2, cls: str = "") -> str:
    """A table; numbers formatted with ``digits`` decimals and right-aligned, text escaped."""
    out = [f'<table class="{esc(cls)}">' if cls else "<table>", "<tr>"]
    out += [f"<th>{esc(h)}</th>" for h in header]
    out.append("</tr>")
    for row in rows:
        out.append("<tr>")
        for k, v in enumerate(row):
            if k == 0:
                out.append(f"<th>{esc(v)}</th>")
            elif isinstance(v, str):  # already formatted: kept as it is, right-aligned if it is a number
                out.append(f'<td class="num">{esc(v)}</td>' if _is_num(v) or v == "-" else f"<td>{esc(v)}</td>")
            elif _is_num(v) or v is None:
                out.append(f'<td class="num">{esc(fmt(v, digits))}</td>')
            else:
                out.append(f"<td>{esc(v)}</td>")
        out.append("</tr>")
    out.append("</table>")
    return "".join(out)


def image(data: bytes, alt: str, *, mime: str = "image/png", cls: str = "fig") -> str:
    """An ``<img>`` holding ``data`` inline as a base64 ``data:`` URI."""
    b64 = base64.b64encode(data).decode("ascii")
    return f'<img class="{esc(cls)}" alt="{esc(alt)}" src="data:{mime};base64,{b64}">'


def note(text: str) -> str:
    return f'<p class="note">{esc(text)}</p>'


def section(ident: str, title: str, body: Sequence[str]) -> str:
    return f'<section id="{esc(ident)}"><h2>{esc(title)}</h2>\n' + "\n".join(body) + "\n</section>"


def page(title: str, meta: Sequence[str], sections: Sequence[str], data: Mapping | None = None) -> str:
    """The whole document; ``data`` (JSON-ready) is embedded as ``<script type="application/json"
    id="report-data">`` for programs reading the report."""
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
             '<meta name="viewport" content="width=device-width, initial-scale=1">',
             f"<title>{esc(title)}</title>", f"<style>{CSS}</style></head><body>", f"<h1>{esc(title)}</h1>"]
    parts += [f'<p class="meta">{esc(m)}</p>' for m in meta]
    parts += list(sections)
    if data is not None:
        blob = json.dumps(data, allow_nan=False, default=str).replace("</", "<\\/")
        parts.append(f'<script type="application/json" id="report-data">{blob}</script>')
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"
