"""A sweep's summary: ``report.html``, ``accuracy.png`` and ``accuracy_table.{md,csv}`` at its root.

:class:`SweepReport` is a Hydra callback (``hydra.callbacks.sweep_report`` in the packaged
config): at the end of every ``python -m haul -m ...`` it gathers the jobs' ``metrics.json``,
writes the page (the Tables I/II grid of :mod:`haul.tables` with a link to each job's page, one
row per job, and a plot of accuracy against the swept parameters) and prints the table as the
sweep's last console lines.  ``python -m haul.report SWEEP_DIR`` does the same afterwards.
"""
from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Dict, List, Optional, Tuple
from urllib.parse import quote

from hydra.experimental.callback import Callback

from haul.io import atomic_write_text
from haul.report.html import esc, figure, fmt, page, table
from haul.tables import MODE_ORDER, collect, grids, tables

log = logging.getLogger("haul")

#: Characters a job folder's name keeps as they are in a link (RFC 3986 allows them in a path);
#: the others (``%``, ``#``, ``?``, spaces, ...) are percent-encoded.
URL_SAFE = "=,+:@;"


def _overrides(job_dir: Path) -> Dict[str, str]:
    import yaml

    f = job_dir / ".hydra" / "overrides.yaml"
    items = (yaml.safe_load(f.read_text()) or []) if f.is_file() else []
    return dict(str(o).lstrip("+~").split("=", 1) for o in items if "=" in str(o))


def jobs(sweep_dir: Path) -> List[Dict]:
    """One entry per job folder with a metrics.json: folder, overrides, metrics (sorted by job number)."""
    out = []
    for f in sweep_dir.glob("*/metrics.json"):
        try:
            m = json.loads(f.read_text())
        except (OSError, json.JSONDecodeError):
            continue
        head = f.parent.name.split("_", 1)[0]
        out.append({"dir": f.parent, "num": int(head) if head.isdigit() else None,
                    "overrides": _overrides(f.parent), "metrics": m})
    return sorted(out, key=lambda j: (j["num"] is None, j["num"] or 0, j["dir"].name))


def swept(js: List[Dict]) -> List[str]:
    """Override keys whose value differs between jobs, in the order the command line gave them."""
    keys: List[str] = []
    for j in js:
        keys += [k for k in j["overrides"] if k not in keys]
    return [k for k in keys if len({j["overrides"].get(k) for j in js}) > 1]


def score(m: Dict) -> Optional[float]:
    """A job's accuracy: its test ``accuracy``, or for ``task=stream`` on a labelled file its
    ``frame_accuracy`` (the frames labelled right); None when it has neither."""
    if "accuracy" in m:
        return float(m["accuracy"])
    if m.get("task") == "stream" and m.get("frame_accuracy") is not None:
        return float(m["frame_accuracy"])
    return None


def _what(js: List[Dict]) -> str:
    """What :func:`score` is for these jobs: frames labelled right when every scored job streamed."""
    scored = [j for j in js if score(j["metrics"]) is not None]
    return "frame-wise accuracy" if scored and all(j["metrics"].get("task") == "stream" for j in scored) \
        else "test accuracy"


def _number(v: Optional[str]) -> Optional[float]:
    try:
        return float(v)
    except (TypeError, ValueError):
        return None


def accuracy_plot(js: List[Dict], keys: List[str], path: Path) -> Optional[Path]:
    """Accuracy against the first numeric swept key, one line per value of the others (else bars)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    js = [j for j in js if score(j["metrics"]) is not None]
    if not js:
        return None
    what = _what(js)
    numeric = [k for k in keys if all(_number(j["overrides"].get(k)) is not None for j in js)]
    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=110)
    if numeric:
        x = numeric[0]
        rest = [k for k in keys if k != x]
        series: Dict[Tuple, List[Tuple[float, float]]] = {}
        for j in js:
            lab = tuple(j["overrides"].get(k) for k in rest)
            series.setdefault(lab, []).append((_number(j["overrides"][x]), 100 * score(j["metrics"])))
        order = sorted(series, key=lambda lab: tuple((MODE_ORDER.get(v, 9), str(v)) for v in lab))
        for lab in order:
            pts = sorted(series[lab])
            name = ", ".join(f"{k}={v}" for k, v in zip(rest, lab)) or "accuracy"
            ax.plot([p[0] for p in pts], [p[1] for p in pts], marker="os^vD<>"[len(ax.lines) % 7], label=name,
                    alpha=0.85)
        ax.set_xlabel(x)
        ax.set_xticks(sorted({p[0] for s in series.values() for p in s}))
        if len(series) > 1 or rest:
            ax.legend(frameon=False)
    else:
        names = [", ".join(f"{k}={j['overrides'].get(k)}" for k in keys) or j["dir"].name for j in js]
        ax.bar(range(len(js)), [100 * score(j["metrics"]) for j in js], color="#2f6fde")
        ax.set_xticks(range(len(js)), names, rotation=30, ha="right", fontsize=8)
    accs = [100 * score(j["metrics"]) for j in js]
    ax.set_ylim(max(0.0, min(accs) - 5), min(100.0, max(accs)) + 1)
    ax.set_ylabel(f"{what} (%)")
    ds = sorted({str(j["metrics"].get("dataset")) for j in js})
    ax.set_title(f"{', '.join(ds)}: {what} per job")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def _page(sweep_dir: Path, js: List[Dict], keys: List[str], rows: List[Dict], plot: Optional[Path]) -> str:
    link = {str(j["dir"]): j["dir"].name for j in js}
    parts = []
    for g in grids(rows):
        body = []
        for mo in g["modes"]:
            cells = [f"{str(mo).capitalize()} mode"]
            for k in g["ks"]:
                r = g["cells"].get((mo, k))
                if r is None:
                    cells.append("—")
                    continue
                rel = link.get(r["run"], Path(r["run"]).name)
                href = esc(quote(str(rel), safe=URL_SAFE))
                cells.append(f'<a href="{href}/report.html">{100 * r["accuracy"]:.2f}%</a>')
            body.append(cells)
        parts.append(f"<h3>{esc(g['title'])}</h3>" + table(["# of Gaussian components"] + [str(k) for k in g["ks"]],
                                                          [[esc(c) if i == 0 else c for i, c in enumerate(r)] for r in body],
                                                          numeric=[False] + [True] * len(g["ks"]), raw=True))
    grid_html = "".join(parts)
    job_rows = []
    for j in js:
        m = j["metrics"]
        href = esc(quote(j["dir"].name, safe=URL_SAFE))
        page_link = (f'<a href="{href}/report.html" title="{esc(j["dir"].name)}">report</a>'
                     if (j["dir"] / "report.html").is_file() else "—")
        acc = f"{100 * score(m):.2f}%" if score(m) is not None else "—"
        job_rows.append([esc(fmt(j["num"])), page_link] + [esc(j["overrides"].get(k, "—")) for k in keys]
                        + [acc, esc(fmt((m.get("timings") or {}).get("total")))])
    jobs_html = table(["job", "page"] + keys + ["accuracy", "seconds"], job_rows,
                      numeric=[True, False] + [False] * len(keys) + [True, True], raw=True)
    what = _what(js)
    plot_html = figure(plot.name, f"{what} against the swept parameters") if plot else ""
    n_acc = sum(score(j["metrics"]) is not None for j in js)
    best = max((j for j in js if score(j["metrics"]) is not None), key=lambda j: score(j["metrics"]), default=None)
    summary = (f"<p>{len(js)} jobs, {n_acc} with a {what}; swept: "
               f"{esc(', '.join(keys) or 'nothing')}.</p>")
    if best is not None:
        summary += (f'<p>Best: <b class="acc">{100 * score(best["metrics"]):.2f}%</b> '
                    f'(<a href="{esc(quote(best["dir"].name, safe=URL_SAFE))}/report.html">'
                    f'job {esc(fmt(best["num"]))}</a>: '
                    + esc(", ".join(f"{k}={best['overrides'].get(k)}" for k in keys)) + ").</p>")
    summary += ('<p class="muted">Also here: accuracy_table.md and accuracy_table.csv (python -m haul.tables), '
                "multirun.yaml (the sweep's config).</p>")
    return page(f"haul sweep: {sweep_dir.name}", str(sweep_dir), [
        ("summary", "Summary", summary), ("table", "Accuracy (paper Tables I/II layout)", grid_html),
        ("plot", "Accuracy against the swept parameters", plot_html), ("jobs", "Jobs", jobs_html)])


def console_table(js: List[Dict], keys: List[str]) -> str:
    """The per-job table the sweep prints at its end."""
    head = ["job"] + keys + ["accuracy", "seconds"]
    rows = [[fmt(j["num"])] + [j["overrides"].get(k, "—") for k in keys]
            + [f"{100 * score(j['metrics']):.2f}%" if score(j["metrics"]) is not None else "—",
               f"{(j['metrics'].get('timings') or {}).get('total', float('nan')):.1f}"] for j in js]
    w = [max(len(str(x)) for x in col) for col in zip(head, *rows)]
    line = lambda r: "  ".join(str(x).ljust(n) if i and i <= len(keys) else str(x).rjust(n)  # noqa: E731
                               for i, (x, n) in enumerate(zip(r, w))).rstrip()
    return "\n".join([line(head), "  ".join("-" * n for n in w)] + [line(r) for r in rows])


def write_sweep_report(sweep_dir: Path) -> str:
    """Write the sweep's page, plot and tables; return the console summary (ends with the page's path)."""
    sweep_dir = Path(sweep_dir)
    js = jobs(sweep_dir)
    if not js:
        return f"sweep {sweep_dir}: no job wrote a metrics.json"
    keys = swept(js)
    rows = collect(sweep_dir)
    plot = accuracy_plot(js, keys, sweep_dir / "accuracy.png")  # None when no job has an accuracy
    text = [f"sweep summary ({len(js)} jobs):", console_table(js, keys)]
    if rows:
        md, csv_text = tables(rows)
        atomic_write_text(sweep_dir / "accuracy_table.md", md + "\n")
        atomic_write_text(sweep_dir / "accuracy_table.csv", csv_text)
        text += ["", md.rstrip()]
    page_path = atomic_write_text(sweep_dir / "report.html", _page(sweep_dir, js, keys, rows, plot))
    text += ["", f"sweep report: {page_path}"]
    return "\n".join(text)


class SweepReport(Callback):
    """Hydra callback: the sweep's report and console summary once every job has finished."""

    def on_multirun_end(self, config, **kwargs) -> None:
        sweep_dir = Path(str(config.hydra.sweep.dir))
        if not sweep_dir.is_dir():
            return
        try:
            print(write_sweep_report(sweep_dir), flush=True)
        except Exception as exc:  # a summary must never turn a finished sweep into a failure
            log.exception("sweep report failed")
            print(f"haul: warning: sweep report not written: {exc}", flush=True)
