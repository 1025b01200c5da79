"""haul.trajectory.plots: every picture is a valid, non-empty PNG/GIF, drawn fast."""
from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from haul.trajectory.plots import generalisation_average_png, generalisation_png, gmr_band_png, skeleton_gif
from haul.trajectory.reconstruct import upright_pose


def _image(path, fmt):
    assert path.is_file() and path.stat().st_size > 1000
    im = Image.open(path)
    im.verify()  # raises on a broken file
    im = Image.open(path)
    assert im.format == fmt
    return im


def test_gmr_band_png_one_and_several_features(tmp_path):
    rng = np.random.default_rng(0)
    L, N = 40, 4
    t = np.linspace(0.0, 1.0, L)
    mean = np.stack([np.sin(2 * np.pi * t + k) for k in range(N * 3)], -1).reshape(L, N, 3)
    demos = mean[None] + 0.1 * rng.standard_normal((5, L, N, 3))
    std = demos.std(0)
    p = gmr_band_png(tmp_path / "band.png", t, mean, std, demos, [f"f{n}" for n in range(N)], max_features=3, title="t")
    im = _image(p, "PNG")
    assert im.size[0] >= 600 and im.size[1] >= 400

    cov = np.einsum("li,ij->lij", std[:, 0] ** 2, np.eye(3))  # (L, 3, 3) for one feature
    ragged = [d[:, 0] for d in demos[:2]] + [demos[2, ::2, 0]]  # another length is spread over t
    p1 = gmr_band_png(tmp_path / "sub" / "one.png", t, mean[:, 0], cov, ragged, "root-spine-neck")
    _image(p1, "PNG")
    with pytest.raises(ValueError, match="std_or_cov"):
        gmr_band_png(tmp_path / "bad.png", t, mean, std[:, :2], None, None)


def test_skeleton_gif_samples_frames_and_keeps_size(tmp_path):
    T = 90
    pose = upright_pose(np.full(15, 0.1))
    X = np.repeat(pose[None], T, 0)
    X[:, 6, 0] += 0.1 * np.sin(np.linspace(0, 2 * np.pi, T))  # wave the left wrist
    p = skeleton_gif(tmp_path / "walk.gif", X, fps=30.0, title="wave", reference=np.repeat(pose[None], T, 0), max_frames=20, dpi=60)
    im = _image(p, "GIF")
    assert im.n_frames == 20
    assert im.size == (240, 240)  # 4 in * 60 dpi
    assert im.info.get("duration", 0) > 33  # 90 frames at 30 Hz in 20 frames: ~150 ms each
    assert p.stat().st_size < 400_000

    short = skeleton_gif(tmp_path / "two.gif", X[:2], fps=10.0)
    assert Image.open(short).n_frames == 2
    with pytest.raises(ValueError, match="positions"):
        skeleton_gif(tmp_path / "bad.gif", X[:, :15], fps=30.0)


def _curves(rng, n_models=6, n_demos=6):
    classes = {}
    for c in ("drink", "walk", "cheer up"):
        M = np.array([[40.0 / m + (0.0 if j <= m else 20.0 / m) for j in range(1, n_demos + 1)] for m in range(1, n_models + 1)])
        M = M + rng.normal(0.0, 0.5, M.shape)
        M[0, 3] = np.inf  # not computable: left blank
        classes[c] = {"inverse_log_likelihood": M.tolist(), "n_demos": n_demos}
    avg = [float(np.mean([np.nanmean(np.where(np.isfinite(v["inverse_log_likelihood"][m]), v["inverse_log_likelihood"][m], np.nan))
                         for v in classes.values()])) for m in range(n_models)]
    return {"classes": classes, "average": avg}


def test_generalisation_png_heatmap_and_curves(tmp_path):
    curves = _curves(np.random.default_rng(1))
    for style in ("heatmap", "curves"):
        p = generalisation_png(tmp_path / f"fig9_{style}.png", curves, style=style)
        im = _image(p, "PNG")
        assert im.size[0] > im.size[1]  # 4 panels in one row
    # ragged rows, no average, one class
    p = generalisation_png(tmp_path / "one.png", {"classes": {"x": {"inverse_log_likelihood": [[1.0, 2.0], [0.5, None]]}}})
    _image(p, "PNG")
    with pytest.raises(ValueError, match="classes"):
        generalisation_png(tmp_path / "bad.png", {"drink": [[1.0]]})
    with pytest.raises(ValueError, match="style"):
        generalisation_png(tmp_path / "bad.png", curves, style="bars")


def test_generalisation_average_png(tmp_path):
    curves = _curves(np.random.default_rng(2))
    p = generalisation_average_png(
        tmp_path / "fig10.png",
        {"MSR Daily Activity 3D": curves["average"] + [None], "HDM05": {"mean": [30.0, 12.0, 8.0, 7.0], "std": [5.0, 2.0, 1.0, 1.0]}},
    )
    _image(p, "PNG")
    with pytest.raises(ValueError, match="non-empty"):
        generalisation_average_png(tmp_path / "bad.png", {})
