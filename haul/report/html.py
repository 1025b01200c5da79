"""Small HTML building blocks shared by the run page and the sweep page (no template engine)."""
from __future__ import annotations

import html
import math
from typing import Any, Iterable, Optional, Sequence

CSS = """
:root { --fg:#1d2330; --muted:#5d6577; --line:#e2e6ee; --bg:#f6f7fb; --card:#fff; --accent:#2f6fde;
        --good:#1f8a4c; --bad:#c0392b; }
* { box-sizing: border-box; }
body { margin:0; font:15px/1.5 system-ui,-apple-system,"Segoe UI",Roboto,"DejaVu Sans",sans-serif;
       color:var(--fg); background:var(--bg); }
header { background:#1d2330; color:#fff; padding:22px 32px; }
header h1 { margin:0; font-size:22px; font-weight:600; }
header .sub { color:#b9c2d6; margin-top:4px; font-size:14px; }
main { max-width:1280px; margin:0 auto; padding:20px 32px 48px; }
nav { display:flex; flex-wrap:wrap; gap:6px 16px; margin:0 0 16px; font-size:14px; }
nav a { color:var(--accent); text-decoration:none; }
section { background:var(--card); border:1px solid var(--line); border-radius:10px; padding:18px 22px;
          margin:0 0 18px; }
h2 { margin:0 0 12px; font-size:18px; }
h3 { margin:16px 0 8px; font-size:15px; color:var(--muted); font-weight:600; }
.kpis { display:flex; flex-wrap:wrap; gap:14px; }
.kpi { border:1px solid var(--line); border-radius:8px; padding:10px 16px; min-width:150px; }
.kpi .v { font-size:26px; font-weight:650; }
.kpi .l { color:var(--muted); font-size:13px; }
table { border-collapse:collapse; font-size:13.5px; margin:4px 0 8px; }
th, td { border-bottom:1px solid var(--line); padding:5px 10px; text-align:left; vertical-align:top; }
th { background:#f0f2f7; font-weight:600; position:sticky; top:0; }
td.n, th.n { text-align:right; font-variant-numeric:tabular-nums; white-space:nowrap; }
td.bad { color:var(--bad); font-weight:600; }
td.good { color:var(--good); }
.scroll { overflow-x:auto; max-width:100%; }
.bar { display:inline-block; height:10px; background:var(--accent); border-radius:2px; vertical-align:middle; }
.grid { display:grid; grid-template-columns:repeat(auto-fill, minmax(380px, 1fr)); gap:14px; }
figure { margin:0; }
figure img { max-width:100%; height:auto; border:1px solid var(--line); border-radius:6px; background:#fff; }
figcaption { color:var(--muted); font-size:13px; margin-top:4px; }
.pair { display:grid; grid-template-columns:1fr 1fr; gap:10px; align-items:start; }
.anim .pair { grid-template-columns:minmax(0, 2fr) minmax(0, 3fr); max-width:1000px; }
.anim { border-top:1px solid var(--line); padding-top:4px; }
details summary { cursor:pointer; color:var(--accent); font-size:14px; }
.muted { color:var(--muted); font-size:13px; }
dl.cfg { display:grid; grid-template-columns:max-content 1fr; gap:2px 16px; margin:0; font-size:14px; }
dl.cfg dt { color:var(--muted); } dl.cfg dd { margin:0; font-family:ui-monospace,Menlo,Consolas,monospace; }
pre { background:#f0f2f7; padding:10px; border-radius:6px; overflow:auto; font-size:12.5px; max-height:420px; }
code { font-family:ui-monospace,Menlo,Consolas,monospace; font-size:13px; }
a { color:var(--accent); }
"""


def esc(x: Any) -> str:
    return html.escape(str(x), quote=True)


def fmt(v: Any) -> str:
    """A table cell's text: numbers to 4 significant digits, booleans as yes/no, None as a dash."""
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return f"{v:,}" if abs(v) >= 10000 else str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if v == 0:
            return "0"
        return f"{v:.3e}" if (abs(v) < 1e-3 or abs(v) >= 1e6) else f"{v:.4g}"
    return str(v)


def is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def table(header: Sequence[str], rows: Iterable[Sequence[Any]], *, numeric: Optional[Sequence[bool]] = None,
          classes: Optional[Iterable[Sequence[str]]] = None, raw: bool = False) -> str:
    """An HTML table; cells are escaped and formatted unless ``raw`` (then they are HTML already)."""
    rows = [list(r) for r in rows]
    if numeric is None:
        numeric = [bool(rows) and all(is_number(r[i]) or r[i] is None for r in rows) for i in range(len(header))]
    cls_rows = list(classes) if classes is not None else [[""] * len(header) for _ in rows]
    out = ['<div class="scroll"><table><thead><tr>']
    out += [f'<th class="{"n" if numeric[i] else ""}">{esc(h)}</th>' for i, h in enumerate(header)]
    out.append("</tr></thead><tbody>")
    for r, cl in zip(rows, cls_rows):
        out.append("<tr>")
        for i, v in enumerate(r):
            c = " ".join(x for x in ("n" if numeric[i] else "", cl[i] if i < len(cl) else "") if x)
            out.append(f'<td class="{c}">{v if raw else esc(fmt(v))}</td>')
        out.append("</tr>")
    out.append("</tbody></table></div>")
    return "".join(out)


def figure(src: str, caption: str = "", alt: str = "") -> str:
    return (f'<figure><img src="{esc(src)}" alt="{esc(alt or caption)}" loading="eager">'
            + (f"<figcaption>{esc(caption)}</figcaption>" if caption else "") + "</figure>")


def page(title: str, subtitle: str, sections: Sequence[tuple]) -> str:
    """A whole page: ``sections`` are ``(anchor, heading, html)``; empty ones are left out."""
    sections = [s for s in sections if s[2]]
    nav = "".join(f'<a href="#{esc(a)}">{esc(h)}</a>' for a, h, _ in sections)
    body = "".join(f'<section id="{esc(a)}"><h2>{esc(h)}</h2>{b}</section>' for a, h, b in sections)
    return ("<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            f"<title>{esc(title)}</title><style>{CSS}</style></head><body>"
            f"<header><h1>{esc(title)}</h1><div class=\"sub\">{esc(subtitle)}</div></header>"
            f"<main><nav>{nav}</nav>{body}</main></body></html>\n")
