"""Pictures of learned motion trajectories (PNG and GIF), drawn with matplotlib's Agg backend.

* :func:`gmr_band_png`: GMR mean ± 2σ of ξ features over the aligned demonstrations.
* :func:`skeleton_gif`: an animated GIF of a (generated) shared-skeleton motion.
* :func:`generalisation_png`: the paper's Fig. 9, inverse log-likelihood of every demo under
  every incrementally trained model, per class.
* :func:`generalisation_average_png`: the paper's Fig. 10, the average curve per dataset.

matplotlib is imported inside the functions; importing this module has no side effects.
Every function writes the file (creating its folder) and returns its path.
"""
from __future__ import annotations

from pathlib import Path
from typing import List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from haul.animation import as_float_array, cube_axes, sample_frames
from haul.skeleton.models import SHARED

__all__ = ["gmr_band_png", "skeleton_gif", "generalisation_png", "generalisation_average_png"]

PathLike = Union[str, Path]
_AXES = ("x", "y", "z")


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _out(path: PathLike) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    return p


_np = as_float_array


# ------------------------------------------------------------------------------------------------
# GMR bands
# ------------------------------------------------------------------------------------------------
def gmr_band_png(
    path: PathLike,
    times,
    mean,
    std_or_cov,
    demos=None,
    feature_name: Union[None, str, Sequence[str]] = None,
    *,
    features: Optional[Sequence[int]] = None,
    max_features: int = 4,
    n_sigma: float = 2.0,
    title: str = "",
    dpi: int = 100,
) -> Path:
    """GMR mean ± ``n_sigma`` σ over the aligned demonstrations, a grid of features × (x, y, z).

    Parameters
    ----------
    path : str or Path
        PNG to write.
    times : array-like, shape (L,)
        Query times of the regression (e.g. normalised time or frame index).
    mean : array-like, shape (L, 3) or (L, N, 3)
        GMR conditional mean of one feature or of N features.
    std_or_cov : array-like, shape like ``mean`` (standard deviations) or ``mean.shape + (3,)``
        (conditional covariances, ``(L, 3, 3)`` / ``(L, N, 3, 3)``; the square roots of their
        diagonals are drawn).
    demos : array-like of shape (n, L, 3) / (n, L, N, 3), or list of (L_i, 3) / (L_i, N, 3), optional
        The (DTW-)aligned demonstrations, drawn thin and grey.  Sequences of another length
        are spread over ``[times[0], times[-1]]``.
    feature_name : str or sequence of str (length N), optional
        Row labels (default ``"feature n"``).
    features : sequence of int, optional
        Which of the N features to draw (default: the first ``max_features``).
    max_features : int
        Most rows drawn when ``features`` is not given.
    n_sigma : float
        Half-width of the band in standard deviations.
    title : str
        Figure title.
    dpi : int

    Returns
    -------
    Path
    """
    t, mu, sd, demo_list, single = _band_inputs(times, mean, std_or_cov, demos)
    L, N, _ = mu.shape
    names = _feature_names(feature_name, single, N)
    rows = list(range(min(N, max(1, int(max_features))))) if features is None else [int(i) for i in features]
    bad = [i for i in rows if not 0 <= i < N]
    if bad:
        raise ValueError(f"gmr_band_png: feature indices {bad} out of range for {N} features")

    plt = _pyplot()
    fig, axes = plt.subplots(len(rows), 3, figsize=(9.0, 2.2 * len(rows) + 0.6), squeeze=False, sharex=True)
    for r, n in enumerate(rows):
        for c in range(3):
            ax = axes[r, c]
            for d in demo_list:
                td = t if len(d) == L else np.linspace(t[0], t[-1], len(d))
                ax.plot(td, d[:, n, c], color="0.6", lw=0.6, alpha=0.6, zorder=1)
            lo = mu[:, n, c] - n_sigma * sd[:, n, c]
            hi = mu[:, n, c] + n_sigma * sd[:, n, c]
            ax.fill_between(t, lo, hi, color="tab:blue", alpha=0.25, lw=0, zorder=2,
                            label=f"±{n_sigma:g}σ" if (r, c) == (0, 0) else None)
            ax.plot(t, mu[:, n, c], color="tab:blue", lw=1.6, zorder=3, label="GMR mean" if (r, c) == (0, 0) else None)
            if r == 0:
                ax.set_title(_AXES[c], fontsize=9)
            if c == 0:
                ax.set_ylabel(names[n], fontsize=8)
            if r == len(rows) - 1:
                ax.set_xlabel("time", fontsize=8)
            ax.tick_params(labelsize=7)
    if demo_list:
        axes[0, 0].plot([], [], color="0.6", lw=0.6, label=f"demos ({len(demo_list)})")
    axes[0, 0].legend(fontsize=6, loc="best")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    out = _out(path)
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out


def _band_inputs(times, mean, std_or_cov, demos):
    """:func:`gmr_band_png`'s arrays: times (L,), mean (L, N, 3), standard deviations (L, N, 3),
    the demos (each (L_i, N, 3)) and whether one feature was given as (L, 3)."""
    t = _np(times).reshape(-1)
    mu = _np(mean)
    if mu.ndim == 2:
        mu = mu[:, None, :]
        single = True
    elif mu.ndim == 3:
        single = False
    else:
        raise ValueError(f"gmr_band_png: mean must have shape (L, 3) or (L, N, 3), got {mu.shape}")
    L, N, D = mu.shape
    if D != 3 or L != t.size:
        raise ValueError(f"gmr_band_png: mean shape {tuple(_np(mean).shape)} does not fit {t.size} times and 3 coordinates")
    s = _np(std_or_cov)
    if single:
        s = s[:, None]
    if s.shape == mu.shape:
        sd = s
    elif s.shape == mu.shape + (3,):
        sd = np.sqrt(np.clip(np.diagonal(s, axis1=-2, axis2=-1), 0.0, None))
    else:
        raise ValueError(
            f"gmr_band_png: std_or_cov must have shape {tuple(_np(mean).shape)} (standard deviations) or "
            f"{tuple(_np(mean).shape) + (3,)} (covariances), got {tuple(_np(std_or_cov).shape)}"
        )
    demo_list: List[np.ndarray] = []
    if demos is not None:
        seqs = [_np(d) for d in demos]
        for d in seqs:
            if single:
                d = d[:, None, :] if d.ndim == 2 else d
            if d.ndim != 3 or d.shape[1:] != (N, 3):
                raise ValueError(f"gmr_band_png: each demo must have shape (L_i, {'3' if single else f'{N}, 3'}), got {d.shape}")
            demo_list.append(d)
    return t, mu, sd, demo_list, single


def _feature_names(feature_name, single: bool, N: int) -> List[str]:
    """Row labels of :func:`gmr_band_png`."""
    if isinstance(feature_name, str):
        return [feature_name] if single else [f"{feature_name} {n}" for n in range(N)]
    if feature_name is None:
        return [f"feature {n}" for n in range(N)]
    names = [str(n) for n in feature_name]
    if len(names) != N:
        raise ValueError(f"gmr_band_png: {len(names)} feature names for {N} features")
    return names


# ------------------------------------------------------------------------------------------------
# skeleton animation
# ------------------------------------------------------------------------------------------------
def _palette_writer(base, colors: int):
    """A :class:`matplotlib.animation.PillowWriter` subclass that writes palette GIF frames."""
    colors = int(colors)

    class _PaletteWriter(base):
        def finish(self):  # noqa: D401 - matplotlib API
            frames = getattr(self, "_frames", None)
            if not colors or not frames:
                return super().finish()
            from PIL import Image

            rgb = [f.convert("RGB") for f in frames]
            pal = rgb[0].quantize(colors=min(max(colors, 2), 256), method=Image.Quantize.MEDIANCUT)
            q = [pal] + [f.quantize(palette=pal, dither=Image.Dither.NONE) for f in rgb[1:]]
            q[0].save(self.outfile, save_all=True, append_images=q[1:], duration=int(1000 / self.fps), loop=0, optimize=False)

    return _PaletteWriter


def _side(name: str) -> str:
    return "tab:red" if name.endswith("_l") else "tab:blue" if name.endswith("_r") else "0.2"


def skeleton_gif(
    path: PathLike,
    positions,
    fps: float,
    title: str = "",
    *,
    reference=None,
    max_frames: int = 60,
    dpi: int = 100,
    size: float = 4.0,
    elev: float = 15.0,
    azim: float = -60.0,
    colors: int = 64,
) -> Path:
    """Animated GIF of a shared-skeleton motion (3-D axes, z up, fixed limits).

    Parameters
    ----------
    path : str or Path
        GIF to write.
    positions : array-like, shape (T, 16, 3)
        Shared-skeleton joint positions (:data:`haul.skeleton.models.SHARED` order), e.g. the
        output of :func:`haul.trajectory.reconstruct.reconstruct`.
    fps : float
        Frame rate of ``positions``; the GIF plays in real time (its frame rate is reduced in
        proportion when frames are dropped).
    title : str
        Title above the axes (the frame index is appended).
    reference : array-like, shape (T, 16, 3), optional
        A second skeleton drawn thin and grey (e.g. a demonstration), same frames.
    max_frames : int
        At most this many frames, sampled evenly (first and last kept), to keep the file small.
    dpi : int
    size : float
        Figure width and height in inches (``size * dpi`` pixels).
    elev, azim : float
        View angles of the 3-D axes.
    colors : int
        Size of the GIF's shared palette (frames are quantised once, with the first frame's
        palette: about 5x smaller files than matplotlib's default full-colour frames).
        0 keeps matplotlib's own encoding.

    Returns
    -------
    Path
        Left bones red, right bones blue, trunk dark grey.
    """
    X = _np(positions)
    if X.ndim != 3 or X.shape[1:] != (SHARED.n_joints, 3) or X.shape[0] < 1:
        raise ValueError(f"skeleton_gif: positions must have shape (T, {SHARED.n_joints}, 3), got {X.shape}")
    R = None
    if reference is not None:
        R = _np(reference)
        if R.shape != X.shape:
            raise ValueError(f"skeleton_gif: reference must have the shape of positions {X.shape}, got {R.shape}")
    if not fps > 0:
        raise ValueError(f"skeleton_gif: fps must be positive, got {fps!r}")
    T = X.shape[0]
    idx, gif_fps = sample_frames(T, max_frames, fps)

    pts = X if R is None else np.concatenate([X, R])
    lo, hi = np.nanmin(pts.reshape(-1, 3), axis=0), np.nanmax(pts.reshape(-1, 3), axis=0)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        lo, hi = -np.ones(3), np.ones(3)
    centre, half = 0.5 * (lo + hi), 0.5 * float(np.max(hi - lo)) * 1.05 + 1e-3

    plt = _pyplot()
    from matplotlib.animation import PillowWriter

    fig = plt.figure(figsize=(size, size))
    ax = cube_axes(fig, (1, 1, 1), centre, half, elev, azim)
    bones = SHARED.bones()
    lines = [ax.plot([], [], [], color=_side(SHARED.joints[c]), lw=2.0)[0] for _, c in bones]
    ref_lines = [ax.plot([], [], [], color="0.6", lw=1.0)[0] for _ in bones] if R is not None else []
    dots = ax.plot([], [], [], "o", color="k", ms=2.0)[0]
    head = ax.set_title(title, fontsize=9)

    def draw(f: int) -> None:
        for (p, c), ln in zip(bones, lines):
            ln.set_data_3d([X[f, p, 0], X[f, c, 0]], [X[f, p, 1], X[f, c, 1]], [X[f, p, 2], X[f, c, 2]])
        for (p, c), ln in zip(bones, ref_lines):
            ln.set_data_3d([R[f, p, 0], R[f, c, 0]], [R[f, p, 1], R[f, c, 1]], [R[f, p, 2], R[f, c, 2]])
        dots.set_data_3d(X[f, :, 0], X[f, :, 1], X[f, :, 2])
        head.set_text(f"{title}  frame {f + 1}/{T}" if title else f"frame {f + 1}/{T}")

    out = _out(path)
    writer = _palette_writer(PillowWriter, colors)(fps=gif_fps)
    with writer.saving(fig, str(out), dpi):
        for f in idx:
            draw(int(f))
            writer.grab_frame()
    plt.close(fig)
    return out


# ------------------------------------------------------------------------------------------------
# generalisation (Fig. 9, Fig. 10)
# ------------------------------------------------------------------------------------------------
def _floats(values) -> np.ndarray:
    """1-D float array; None (not computed) becomes NaN."""
    if hasattr(values, "detach"):
        values = values.detach().cpu().numpy()
    if isinstance(values, np.ndarray):
        return values.astype(np.float64).reshape(-1)
    return np.array([np.nan if v is None else float(v) for v in values], dtype=np.float64)


def _matrix(rows, what: str) -> np.ndarray:
    """Ragged list of rows -> float matrix padded with NaN (a flat list is one row)."""
    rows = list(rows)
    if rows and all(r is None or np.ndim(r) == 0 for r in rows):
        rows = [rows]
    rows = [_floats(r) for r in rows]
    if not rows:
        raise ValueError(f"{what}: no rows")
    width = max(len(r) for r in rows)
    M = np.full((len(rows), width), np.nan)
    for i, r in enumerate(rows):
        M[i, : len(r)] = r
    return M


def _robust_range(M: np.ndarray, robust: bool) -> Tuple[float, float]:
    v = M[np.isfinite(M)]
    if v.size == 0:
        return 0.0, 1.0
    lo, hi = (np.percentile(v, [2.0, 98.0]) if robust else (v.min(), v.max()))
    if hi <= lo:
        hi = lo + 1.0
    return float(lo), float(hi)


def _class_panels(curves: Mapping) -> List[Tuple[str, np.ndarray]]:
    """``(label, models x demos matrix)`` per class of :func:`generalisation_png`'s ``curves``
    (NaN where not computed; padded to ``n_demos`` columns)."""
    panels: List[Tuple[str, np.ndarray]] = []
    for label, entry in curves["classes"].items():
        if not isinstance(entry, Mapping) or "inverse_log_likelihood" not in entry:
            raise ValueError(f"generalisation_png: class {label!r} needs an 'inverse_log_likelihood' entry (models x demos)")
        M = _matrix(entry["inverse_log_likelihood"], f"generalisation_png: class {label!r}")
        n = int(entry.get("n_demos", M.shape[1]))
        if n > M.shape[1]:
            M = np.concatenate([M, np.full((M.shape[0], n - M.shape[1]), np.nan)], axis=1)
        M[~np.isfinite(M)] = np.nan
        panels.append((str(label), M[:, : max(n, 1)]))
    return panels


def _heatmap_panel(fig, ax, M: np.ndarray, vmin: float, vmax: float, robust: bool) -> None:
    """Models (rows) x demos (columns), with the staircase ``j = m`` and a colour bar."""
    n_models, n_demos = M.shape
    im = ax.imshow(np.ma.masked_invalid(M), origin="lower", aspect="auto", cmap="viridis_r", vmin=vmin, vmax=vmax,
                   extent=(0.5, n_demos + 0.5, 0.5, n_models + 0.5), interpolation="nearest")
    # staircase j = m: left of it the model's own training demos
    steps_x = [0.5]
    steps_y = [0.5]
    for m in range(1, n_models + 1):
        steps_x += [min(m, n_demos) + 0.5, min(m, n_demos) + 0.5]
        steps_y += [m - 0.5, m + 0.5]
    ax.plot(steps_x[1:], steps_y[1:], color="w", lw=1.0, ls="--")
    ax.set_xlabel("demo j", fontsize=8)
    ax.set_ylabel("model m (trained on 1..m)", fontsize=8)
    cb = fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04, extend="both" if robust else "neither")
    cb.ax.tick_params(labelsize=6)


def _model_curves_panel(plt, ax, M: np.ndarray, vmin: float, vmax: float) -> None:
    """One line per model over the demos, coloured by ``m``."""
    n_models, n_demos = M.shape
    cmap = plt.get_cmap("viridis")
    js = np.arange(1, n_demos + 1)
    for m in range(n_models):
        ax.plot(js, M[m], color=cmap(m / max(n_models - 1, 1)), lw=1.0, marker=".", ms=3, label=f"m={m + 1}")
    ax.set_ylim(vmin - 0.05 * (vmax - vmin), vmax + 0.05 * (vmax - vmin))
    ax.set_xlabel("demo j", fontsize=8)
    ax.set_ylabel("inverse log-likelihood", fontsize=8)
    if n_models <= 12:
        ax.legend(fontsize=5, ncol=2)


def generalisation_png(
    path: PathLike,
    curves: Mapping,
    *,
    style: str = "heatmap",
    robust: bool = True,
    ncols: int = 4,
    title: str = "Inverse log-likelihood (lower is better)",
    dpi: int = 100,
) -> Path:
    """The paper's Fig. 9: inverse log-likelihood of every demo j under every model m, per class.

    Model ``m`` is trained incrementally on demos ``1..m``; demos ``j <= m`` are its training
    data, ``j > m`` unseen ones.

    Parameters
    ----------
    path : str or Path
        PNG to write.
    curves : dict
        ``{"classes": {label: {"inverse_log_likelihood": [[...], ...], "n_demos": n}, ...},
        "average": [...]}``.  ``inverse_log_likelihood`` is an ``M x n`` nested list (or
        array): row ``m-1`` for model ``m = 1..M``, column ``j-1`` for demo ``j = 1..n``
        (values averaged over features; None, NaN or inf where not computed, drawn blank;
        ragged rows are padded).  This is the ``"classes"`` layout of
        :func:`haul.trajectory.generalisation.generalisation_curves`; its other keys are ignored.
        ``n_demos`` is optional (defaults to the number of columns).  ``average`` (optional):
        one value per model ``m`` (e.g. the mean over classes and demos), drawn as an extra
        panel.
    style : {"heatmap", "curves"}
        ``heatmap``: models (rows) × demos (columns) per class, with the staircase ``j = m``
        separating training from unseen demos.  ``curves``: one line per model over the demos,
        coloured by ``m``.
    robust : bool
        Colour range from the 2nd-98th percentile of each class (a poor model 1 would otherwise
        flatten the rest).
    ncols : int
        Panels per row.
    title : str
    dpi : int

    Returns
    -------
    Path
    """
    if style not in ("heatmap", "curves"):
        raise ValueError(f"generalisation_png: style must be 'heatmap' or 'curves', got {style!r}")
    if not isinstance(curves, Mapping) or not isinstance(curves.get("classes"), Mapping) or not curves["classes"]:
        raise ValueError(
            "generalisation_png: curves must be a dict {'classes': {label: {'inverse_log_likelihood': "
            "[[...] per model m], 'n_demos': n}}, 'average': [...]} with at least one class"
        )
    panels = _class_panels(curves)
    average = curves.get("average")
    avg = None if average is None or len(average) == 0 else _floats(average)
    n_panels = len(panels) + (avg is not None)
    nc = max(1, min(int(ncols), n_panels))
    nr = int(np.ceil(n_panels / nc))

    plt = _pyplot()
    fig, axes = plt.subplots(nr, nc, figsize=(3.4 * nc, 2.9 * nr + 0.5), squeeze=False)
    flat = axes.reshape(-1)
    for k, (label, M) in enumerate(panels):
        ax = flat[k]
        vmin, vmax = _robust_range(M, robust)
        if style == "heatmap":
            _heatmap_panel(fig, ax, M, vmin, vmax, robust)
        else:
            _model_curves_panel(plt, ax, M, vmin, vmax)
        ax.set_title(label, fontsize=9)
        ax.tick_params(labelsize=7)
    if avg is not None:
        ax = flat[len(panels)]
        ax.plot(np.arange(1, avg.size + 1), avg, color="k", marker="o", ms=3)
        ax.set_title("average", fontsize=9)
        ax.set_xlabel("model m", fontsize=8)
        ax.set_ylabel("inverse log-likelihood", fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in flat[n_panels:]:
        ax.set_visible(False)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    out = _out(path)
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out


def generalisation_average_png(
    path: PathLike,
    averages: Mapping[str, Union[Sequence[float], Mapping[str, Sequence[float]]]],
    *,
    title: str = "Average inverse log-likelihood",
    dpi: int = 100,
) -> Path:
    """The paper's Fig. 10: the average inverse log-likelihood per model m, one curve per dataset.

    Parameters
    ----------
    path : str or Path
        PNG to write.
    averages : dict
        ``{dataset: [v_1, ..., v_M]}`` with ``v_m`` the inverse log-likelihood of model ``m``
        averaged over classes, demos and features (e.g. ``curves["average"]`` of
        :func:`generalisation_png` /
        :func:`haul.trajectory.generalisation.generalisation_curves`), or
        ``{dataset: {"mean": [...], "std": [...]}}`` to shade ± one standard deviation (e.g.
        ``{"mean": curves["average"], "std": curves["average_std"]}``).  Datasets may have
        different M; None entries are left out.
    title : str
    dpi : int

    Returns
    -------
    Path
    """
    if not isinstance(averages, Mapping) or not averages:
        raise ValueError("generalisation_average_png: averages must be a non-empty dict {dataset: [value per model m]}")
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5.0, 3.4))
    for name, v in averages.items():
        if isinstance(v, Mapping):
            if "mean" not in v:
                raise ValueError(f"generalisation_average_png: dataset {name!r}: a dict entry needs 'mean' (and optionally 'std')")
            mean = _floats(v["mean"])
            std = _floats(v["std"]) if v.get("std") is not None else None
        else:
            mean, std = _floats(v), None
        if mean.size == 0:
            raise ValueError(f"generalisation_average_png: dataset {name!r} has no values")
        m = np.arange(1, mean.size + 1)
        (line,) = ax.plot(m, mean, marker="o", ms=3, lw=1.4, label=str(name))
        if std is not None:
            if std.shape != mean.shape:
                raise ValueError(f"generalisation_average_png: dataset {name!r}: std has {std.size} values, mean {mean.size}")
            ax.fill_between(m, mean - std, mean + std, color=line.get_color(), alpha=0.2, lw=0)
    ax.set_xlabel("model m (trained on demos 1..m)", fontsize=9)
    ax.set_ylabel("inverse log-likelihood", fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    if title:
        ax.set_title(title, fontsize=10)
    fig.tight_layout()
    out = _out(path)
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out
