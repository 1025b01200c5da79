"""``report.html`` of one run: config, accuracy, timings, trajectories, animations, robot checks.

The main job writes it as its last stage (:func:`write_run_page`, through ``ctx.outputs``, so it
is published with the other results); images are referenced relative to the page, so the folder
is the unit to copy.  ``python -m haul.report RUN_DIR`` renders it again from a finished folder.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

from haul.report.html import esc, figure, fmt, is_number, page, table

# sub-dicts with more scalar entries than this (per joint, per keypoint) stay in metrics.json
MAX_SUBKEYS = 8
BAD_IF_POSITIVE = ("violation", "saturated", "fall", "collision", "slip")
# written by the app and Hydra after the task returns, so not yet in the staging folder
PUBLISHED_LATER = ("metrics.json", "config.yaml", "haul.log")
GOOD_IF_TRUE = ("feasible", "stable", "ok", "within", "standing")


def _safe(label: str) -> str:  # the file stem the trajectory and robot stages use for a class
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in label)


def _files(root: Path, pattern: str) -> List[str]:
    return sorted(str(p.relative_to(root)) for p in root.glob(pattern) if p.is_file())


# ---------------------------------------------------------------- sections

def _summary(m: Dict, cfg: Dict, overrides: Sequence[str]) -> str:
    kpis = []
    if "accuracy" in m:
        kpis.append((f"{100 * m['accuracy']:.2f}%", f"test accuracy ({m.get('test_instances', '?')} test samples)"))
    if m.get("classes"):
        kpis.append((str(len(m["classes"])), "classes"))
    if (m.get("counts") or {}).get("total") is not None:
        kpis.append((str(m["counts"]["total"]), "instances"))
    if m.get("task") == "stream":
        for key, what in (("frame_accuracy", "frames labelled right"), ("live_frame_accuracy", "right as seen live")):
            if m.get(key) is not None:
                kpis.append((f"{100 * m[key]:.1f}%", what))
        if m.get("ms_per_live_window_median") is not None:
            kpis.append((f"{m['ms_per_live_window_median']:.2f} ms", "per live window (median)"))
    if m.get("classify_ms_per_activity") is not None:
        kpis.append((f"{m['classify_ms_per_activity']:.1f} ms", "per activity, raw sequence → label"))
    rob = m.get("robot") or {}
    if rob.get("ik_error_after_mean_m") is not None:
        kpis.append((f"{1000 * rob['ik_error_after_mean_m']:.1f} mm", "robot IK keypoint error (mean)"))
    tot = sum(v for k, v in (m.get("timings") or {}).items() if k != "total")
    if tot:
        kpis.append((f"{(m.get('timings') or {}).get('total', tot):.1f} s", "wall time"))
    kp = "".join(f'<div class="kpi"><div class="v">{esc(v)}</div><div class="l">{esc(l)}</div></div>' for v, l in kpis)
    g = lambda *ks: _get(cfg, *ks)  # noqa: E731
    if m.get("task") == "stream":  # the model's own training options are in its run; this run's are the stream's
        rows = [("task", "stream"), ("model", m.get("model")), ("input", m.get("input")),
                ("source", g("dataset", "source")),
                ("windows", f"{m.get('window')} frames every {m.get('hop')} (at the model's rate"
                 + (f", {m['fps']:g} fps)" if m.get("fps") else ")")),
                ("live windows", f"{m.get('live_window')} frames every {m.get('live_hop')}"
                 if m.get("live_window") is not None else "the windows"),
                ("switch / weight", f"{m.get('switch')} s / {m.get('weight')}"),
                ("live lag", f"{m.get('live_lag')} s" if m.get("live_lag") else None),
                ("haul version", m.get("haul_version")), ("overrides", " ".join(overrides) if overrides else "none")]
    else:
        rows = [("task", g("task", "name")), ("dataset", g("dataset", "name") if g("dataset", "name") == g("dataset", "source")
                 else f"{g('dataset', 'name')} (source {g('dataset', 'source')})"),
                ("protocol", g("dataset", "protocol")), ("mode", g("mode", "name")),
                ("features", g("features", "name")), ("aligner", f"{g('aligner', 'name')}, length {g('aligner', 'length')}"),
                ("encoder", f"{g('encoder', 'name')}, K={g('encoder', 'K')}"), ("classifier", g("classifier", "name")),
                ("trajectory", f"K={g('trajectory', 'K')}, covariance {g('trajectory', 'covariance')}"
                 if g("trajectory", "enabled") else ("off" if g("trajectory") else None)),
                ("robot", g("robot", "name")), ("playback", g("playback", "name")),
                ("seed / device", f"{m.get('seed', g('seed'))} / {m.get('device', g('device'))}"),
                ("haul version", m.get("haul_version")),
                ("overrides", " ".join(overrides) if overrides else "none")]
    dl = "".join(f"<dt>{esc(k)}</dt><dd>{esc(fmt(v))}</dd>" for k, v in rows
                 if v is not None and "None" not in str(v))
    return f'<div class="kpis">{kp}</div><h3>Configuration</h3><dl class="cfg">{dl}</dl>'


def _get(d: Any, *keys: str) -> Any:
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return None
        d = d[k]
    return d


def _accuracy(m: Dict, root: Path) -> str:
    if "accuracy" not in m:
        return ""
    out = [f'<p>Test accuracy <b class="acc">{100 * m["accuracy"]:.2f}%</b> on {esc(m.get("test_instances", "?"))} '
           f'test samples ({esc(m.get("protocol", ""))} protocol, {esc(m.get("mode", ""))} mode).</p>']
    per = m.get("per_class_accuracy") or {}
    conf = m.get("confusion")
    names = m.get("class_names") or list(per)
    support = {c: sum(row) for c, row in zip(names, conf)} if conf else {}
    rows = []
    for c, a in per.items():
        bar = f'<span class="bar" style="width:{120 * a:.0f}px"></span> ' if a is not None else ""
        rows.append([esc(c), f"{bar}{esc(fmt(None if a is None else 100 * a))}{'%' if a is not None else ''}",
                     esc(support.get(c, "—"))])
    left = "<h3>Per-class accuracy</h3>" + table(["class", "accuracy", "test samples"], rows,
                                                 numeric=[False, True, True], raw=True) if rows else ""
    right = figure("confusion.png", "confusion matrix (rows: truth, columns: prediction)") \
        if (root / "confusion.png").is_file() else ""
    folds = m.get("folds") or []
    ftab = ("<h3>Folds</h3>" + table(["fold", "test subjects", "test samples", "accuracy"],
                                     [[f["fold"], ", ".join(map(str, f.get("test_subjects", []))), f.get("n_test"),
                                       f"{100 * f['accuracy']:.2f}%"] for f in folds], numeric=[False, False, True, True])
            if len(folds) > 1 else "")
    return "".join(out) + f'<div class="pair"><div>{left}{ftab}</div><div>{right}</div></div>'


def _timings(m: Dict) -> str:
    t = m.get("timings") or {}
    if not t:
        return ""
    top = max(t.values()) or 1.0
    rows = [[esc(k), esc(f"{v:.2f}"), f'<span class="bar" style="width:{300 * v / top:.0f}px"></span>']
            for k, v in t.items()]
    return table(["stage", "seconds", ""], rows, numeric=[False, True, False], raw=True)


def _trajectories(m: Dict, root: Path) -> str:
    out = []
    out += [figure(f, "generalisation (paper Fig. 9): inverse log-likelihood of demo j under the model "
                      "trained on demos 1..m, per class") for f in _files(root, "generalisation.png")]
    avg = [figure(f, "average generalisation curve (paper Fig. 10)") for f in _files(root, "generalisation_average.png")]
    if avg:
        out.append('<div class="grid" style="margin-top:12px">' + "".join(avg) + "</div>")
    bands = _files(root, "trajectories/*_gmr.png")
    if bands:
        out.append("<h3>GMR mean ± 2σ over the aligned demos</h3>")
        out.append('<div class="grid">' + "".join(figure(f, Path(f).stem[:-4]) for f in bands) + "</div>")
    tr = (m.get("trajectory") or {}).get("classes") or {}
    if tr:
        keys = sorted({k for v in tr.values() for k, x in v.items() if is_number(x) or x is None})
        out.append("<h3>Per class</h3>" + table(["class"] + keys, [[c] + [v.get(k) for k in keys] for c, v in tr.items()]))
    return "".join(out)


def _animations(m: Dict, root: Path) -> str:
    classes = list((m.get("trajectory") or {}).get("classes") or m.get("classes") or [])
    cells = []
    for c in classes:
        stem = _safe(c)
        human, robot = root / f"trajectories/{stem}.gif", root / f"robot/{stem}.gif"
        if not (human.is_file() or robot.is_file()):
            continue
        pair = "".join(figure(str(p.relative_to(root)), cap) for p, cap in
                       ((human, "generated skeleton"), (robot, "robot")) if p.is_file())
        cells.append(f'<div class="anim"><h3>{esc(c)}</h3><div class="pair">{pair}</div></div>')
    return "".join(cells)


def _flatten(entry: Dict) -> Dict[str, Dict[str, Any]]:
    """``{section: {column: scalar}}`` from one class's robot entry (generic over whatever keys exist)."""
    sections: Dict[str, Dict[str, Any]] = {}
    for key, val in entry.items():
        if isinstance(val, dict):
            sec = sections.setdefault(key, {})
            for k, v in val.items():
                if isinstance(v, dict):
                    scal = {kk: vv for kk, vv in v.items() if not isinstance(vv, (dict, list))}
                    if 0 < len(scal) <= MAX_SUBKEYS:
                        sec.update({f"{k}.{kk}": vv for kk, vv in scal.items()})
                elif isinstance(v, list):
                    if v and all(isinstance(x, str) for x in v):
                        continue  # names (keypoints, joints): the same for every class
                    sec[f"{k} (n)"] = len(v)
                else:
                    sec[k] = v
        elif isinstance(val, list):
            sections.setdefault("per class", {})[f"{key} (n)"] = len(val)
        else:
            sections.setdefault("per class", {})[key] = val
    return sections


def _cell_class(col: str, v: Any) -> str:
    name = col.lower()
    if any(b in name for b in BAD_IF_POSITIVE) and ((is_number(v) and v > 0) or v is True):
        return "bad"
    if any(g in name.split(".")[-1] for g in GOOD_IF_TRUE) and isinstance(v, bool):
        return "good" if v else "bad"
    return ""


def _pct(v: float) -> str:
    return f"{100 * v:.2f}%"


def _stream(m: Dict, root: Path) -> str:
    """``task=stream``: what was labelled, how well and how fast, and the timeline."""
    if m.get("task") != "stream":
        return ""
    out = [f"<p>{esc(m.get('input', '?'))}: {esc(m.get('frames', '?'))} frames, {esc(m.get('windows', '?'))} windows "
           f"and {esc(m.get('live_windows', '?'))} live windows; {esc(m.get('untracked_frames', 0))} frames "
           "untracked.</p>"]
    rows = [[what, f"{100 * m[key]:.2f}%"] for key, what in (
        ("frame_accuracy", "frame labels (frame_labels.csv: every window over the frame, at the end)"),
        ("live_frame_accuracy", "as seen live (live_labels.csv: the label on screen as the frame came)"),
        ("lagged_frame_accuracy", f"{m.get('live_lag')} s late (live_labels.csv: lagged_label)"))
        if m.get(key) is not None]
    if rows:
        out.append("<h3>Frames labelled right (a labelled file)</h3>" + table(["labels", "right"], rows))
    bodies = m.get("bodies") or {}
    if bodies:  # stream.bodies: each person's frames, and a labelled file's accuracies of each
        cols = [("frames", "frames", str), ("windows", "windows", str), ("untracked_windows", "untracked windows", str),
                ("first_frame", "first frame", str), ("first_time", "first time (s)", lambda v: f"{v:.3f}"),
                ("frame_accuracy", "frame labels right", _pct), ("live_frame_accuracy", "right as seen live", _pct),
                ("lagged_frame_accuracy", f"{m.get('live_lag')} s late", _pct)]
        cols = [c for c in cols if any(b.get(c[0]) is not None for b in bodies.values())]
        out.append("<h3>People (stream.bodies)</h3>" + table(
            ["body"] + [c[1] for c in cols],
            [[b] + ["" if e.get(k) is None else show(e[k]) for k, _, show in cols] for b, e in bodies.items()]))
    speed = [[what, f"{m[key]:.3f}"] for key, what in (("ms_per_window_median", "per window"),
                                                        ("ms_per_live_window_median", "per live window"))
             if m.get(key) is not None]
    if speed:
        out.append("<h3>Milliseconds (median wall)</h3>" + table(["", "ms"], speed))
    if (root / "timeline.png").is_file():
        out.append(figure("timeline.png", "per-frame labels: a row each, white where none was given yet"))
    return "".join(out)


def _robot(m: Dict) -> str:
    rob = m.get("robot") or {}
    classes = rob.get("classes") or {}
    if not rob:
        return ""
    top = [(k, v) for k, v in rob.items() if k != "classes" and not isinstance(v, (dict, list))]
    out = ['<dl class="cfg">' + "".join(f"<dt>{esc(k)}</dt><dd>{esc(fmt(v))}</dd>" for k, v in top) + "</dl>"]
    for k, v in rob.items():
        if k != "classes" and isinstance(v, dict):
            flat = _flatten({k: v}).get(k, {})
            if flat:
                out.append(f"<h3>{esc(k)}</h3>" + table(list(flat), [list(flat.values())]))
    flat = {c: _flatten(e) for c, e in classes.items()}
    names: List[str] = []
    for f in flat.values():
        names += [s for s in f if s not in names]
    for sec in names:
        cols: List[str] = []
        for f in flat.values():
            cols += [c for c in f.get(sec, {}) if c not in cols]
        values = {c: [f.get(sec, {}).get(col) for col in cols] for c, f in flat.items()}
        first = next(iter(values.values()))
        const = [i for i in range(len(cols)) if len(values) > 1
                 and len({json.dumps(v[i], sort_keys=True, default=str) for v in values.values()}) == 1]
        varying = [i for i in range(len(cols)) if i not in const]
        common = ", ".join(f"{cols[i]} {fmt(first[i])}" for i in const if first[i] is not None)
        out.append(f"<h3>{esc(sec)}</h3>" + (f'<p class="muted">same for every class: {esc(common)}</p>' if common else ""))
        if varying:
            rows = [[c] + [v[i] for i in varying] for c, v in values.items()]
            cls = [[""] + [_cell_class(cols[i], v[i]) for i in varying] for v in values.values()]
            out.append(table(["class"] + [cols[i] for i in varying], rows, classes=cls))
    out.append('<p class="muted">Per-joint and per-keypoint details are in metrics.json under robot.classes.</p>')
    return "".join(out)


def _file_list(root: Path, pending: Sequence[str] = ()) -> str:
    files = sorted(p for p in root.rglob("*") if p.is_file() and not p.name.startswith(".")
                   and ".hydra" not in p.parts and p.name != "report.html")
    files += [root / n for n in pending if not (root / n).is_file()]
    if not files:
        return ""
    rows = [[f'<a href="{esc(p.relative_to(root))}">{esc(p.relative_to(root))}</a>',
             esc(f"{p.stat().st_size / 1024:.1f} kB" if p.is_file() else "—")] for p in sorted(files)]
    folders: Dict[str, int] = {}
    for p in files:
        folders[p.relative_to(root).parts[0] if len(p.relative_to(root).parts) > 1 else "."] = \
            folders.get(p.relative_to(root).parts[0] if len(p.relative_to(root).parts) > 1 else ".", 0) + 1
    summary = ", ".join(f"{n} in {f}/" if f != "." else f"{n} at the top" for f, n in sorted(folders.items()))
    return (f'<p class="muted">{len(files)} files ({esc(summary)}); every file is described in the README.</p>'
            f"<details><summary>List them</summary>{table(['file', 'size'], rows, numeric=[False, True], raw=True)}"
            "</details>")


def render(root: Path, metrics: Dict, cfg: Optional[Dict] = None, overrides: Sequence[str] = (),
           config_yaml: str = "", run_name: str = "", pending: Sequence[str] = ()) -> str:
    """The page's HTML for the results under ``root`` (images referenced relative to it)."""
    root, cfg = Path(root), cfg or {}
    m = metrics
    acc = f" — accuracy {100 * m['accuracy']:.2f}%" if "accuracy" in m else ""
    title = f"haul: {m.get('dataset', _get(cfg, 'dataset', 'name')) or 'run'}{acc}"
    sub = " · ".join(x for x in (run_name, f"task={m.get('task', _get(cfg, 'task', 'name'))}") if x)
    cfg_block = (f"<details><summary>Full config (config.yaml)</summary><pre>{esc(config_yaml)}</pre></details>"
                 if config_yaml else "")
    sections: List[Tuple[str, str, str]] = [
        ("summary", "Summary", _summary(m, cfg, overrides) + cfg_block),
        ("accuracy", "Action labels", _accuracy(m, root)),
        ("stream", "Stream", _stream(m, root)),
        ("trajectories", "Motion trajectories", _trajectories(m, root)),
        ("animations", "Skeleton and robot", _animations(m, root)),
        ("robot", "Robot feasibility", _robot(m)),
        ("timings", "Timings", _timings(m)),
        ("files", "Files", _file_list(root, pending)),
    ]
    return page(title, sub, sections)


def write_run_page(ctx) -> Path:
    """Write ``report.html`` into the run's staged outputs (the main job's last stage)."""
    with ctx.timer("report"):
        return _write(ctx)


def _write(ctx) -> Path:
    from omegaconf import OmegaConf

    from haul import __version__

    m = dict(ctx.metrics)
    m.setdefault("task", ctx.cfg.task.name)
    m.setdefault("haul_version", __version__)
    m["timings"] = ctx.timer.as_dict()
    cfg = OmegaConf.to_container(ctx.cfg, resolve=True)
    text = render(ctx.outputs.staging, m, cfg, _overrides(), OmegaConf.to_yaml(ctx.cfg, resolve=True),
                  run_name=Path(ctx.run_dir).name, pending=PUBLISHED_LATER)
    return ctx.outputs.write_text("report.html", text)


def _overrides() -> List[str]:
    try:
        from hydra.core.hydra_config import HydraConfig

        return list(HydraConfig.get().overrides.task) if HydraConfig.initialized() else []
    except Exception:  # pragma: no cover - outside Hydra
        return []


def render_folder(run_dir: Path) -> Path:
    """Render ``report.html`` again from a finished run folder (its metrics.json and config.yaml)."""
    import yaml

    run_dir = Path(run_dir)
    m = json.loads((run_dir / "metrics.json").read_text())
    cfg_text = (run_dir / "config.yaml").read_text() if (run_dir / "config.yaml").is_file() else ""
    ov_file = run_dir / ".hydra" / "overrides.yaml"
    overrides = yaml.safe_load(ov_file.read_text()) if ov_file.is_file() else []
    from haul.io import atomic_write_text

    return atomic_write_text(run_dir / "report.html",
                             render(run_dir, m, yaml.safe_load(cfg_text) if cfg_text else {}, overrides or [],
                                    cfg_text, run_name=run_dir.name))
