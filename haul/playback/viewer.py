"""Animated GIFs of a playback: DART's OpenSceneGraph viewer under a display, else matplotlib.

When a display is available (``DISPLAY`` set, e.g. under ``xvfb-run``), DART's viewer draws each
frame in a window that is grabbed with Pillow (the wheel's offscreen capture does not work); the
viewer runs in a child process (:func:`viewer_main`) so that a broken GL stack cannot take the run
down.  Otherwise, or when the viewer fails, :func:`haul.robots.plots.robot_gif` (matplotlib) draws
the reached joint trajectory.  The returned dict says which renderer made the file and why.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path
from typing import Any, Dict, Optional, Sequence, Union

import numpy as np

from haul.playback.skeleton import dart, dof_names, full_targets, load_skeleton

__all__ = ["render_gif", "viewer_main"]

PathLike = Union[str, Path]


def render_gif(path: PathLike, robot, result, *, max_frames: int = 60, size: Sequence[int] = (480, 480),
               timeout: float = 120.0, human_positions=None, title: str = "") -> Dict[str, Any]:
    """Animate ``result.reached`` (a :class:`haul.playback.dart.PlaybackResult`).

    Parameters
    ----------
    path : str or Path
        GIF to write.
    robot : NaoRobot or similar
    result : PlaybackResult
        ``reached`` (T, n_joints) and, for a floating base, ``base`` (T, 6).
    max_frames : int
        Most frames in the GIF (sampled evenly).
    size : sequence of 2 int
        Viewer window width, height (pixels).
    timeout : float
        Seconds the viewer's child process may take before matplotlib is used instead.
    human_positions : array-like, shape (T, 16, 3), optional
        Drawn beside the robot (matplotlib renderer only).
    title : str

    Returns
    -------
    dict
        ``renderer`` (``"dart-viewer"`` or ``"matplotlib"``), ``frames``, ``path`` and, when the
        viewer was not used, ``reason``.
    """
    path = Path(path)
    if not os.environ.get("DISPLAY"):
        reason = "no display (DISPLAY unset): run under xvfb-run for DART's viewer"
    else:
        try:
            n = _viewer_gif(path, robot, result, max_frames, size, timeout)
            return {"renderer": "dart-viewer", "frames": n, "path": str(path)}
        except Exception as exc:  # noqa: BLE001 - fall back, and say why
            reason = f"DART viewer failed: {exc}"
            warnings.warn(f"playback render: {reason}; drawing with matplotlib instead", RuntimeWarning)
    from haul.robots.plots import robot_gif

    robot_gif(path, robot, result.reached, human_positions, result.fps, title or "robot (DART playback)",
              max_frames=max_frames)
    return {"renderer": "matplotlib", "frames": min(max_frames, result.reached.shape[0]), "path": str(path),
            "reason": reason}


def _write_gif(path: Path, frames, fps: float) -> None:
    from PIL import Image

    imgs = [Image.open(f).convert("RGB") for f in frames]
    pal = imgs[0].quantize(colors=64, method=Image.Quantize.MEDIANCUT)
    q = [pal] + [im.quantize(palette=pal, dither=Image.Dither.NONE) for im in imgs[1:]]
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.gif")
    q[0].save(tmp, save_all=True, append_images=q[1:], duration=int(1000 / fps), loop=0)
    os.replace(tmp, path)


def _viewer_gif(path: Path, robot, result, max_frames: int, size, timeout: float) -> int:
    """Render frames with DART's viewer in a child process; write the GIF here."""
    T = result.reached.shape[0]
    idx = np.unique(np.round(np.linspace(0, T - 1, max(1, min(max_frames, T)))).astype(int))
    full_names, P = full_targets(robot, result.reached[idx])
    base = getattr(result, "base", None)
    with tempfile.TemporaryDirectory(prefix="haul-viewer-") as d:
        d = Path(d)
        (d / "robot.urdf").write_text(robot.urdf, encoding="utf-8")
        np.save(d / "q.npy", P)
        if base is not None:
            np.save(d / "base.npy", np.asarray(base)[idx])
        job = {"urdf": str(d / "robot.urdf"), "q": str(d / "q.npy"), "names": full_names, "out": str(d),
               "size": [int(v) for v in size], "base": str(d / "base.npy") if base is not None else None}
        (d / "job.json").write_text(json.dumps(job), encoding="utf-8")
        code = "import sys; from haul.playback.viewer import viewer_main; sys.exit(viewer_main(sys.argv[1]))"
        try:
            p = subprocess.run([sys.executable, "-c", code, str(d / "job.json")], capture_output=True, text=True,
                               timeout=timeout, env=dict(os.environ))
        except subprocess.TimeoutExpired:
            raise RuntimeError(f"the viewer took over {timeout:g} s") from None
        frames = sorted(d.glob("frame_*.png"))
        if p.returncode != 0 or len(frames) != len(idx):
            lines = [ln.strip() for ln in (p.stderr or p.stdout or "").splitlines() if ln.strip()]
            raise RuntimeError(f"viewer process exited {p.returncode} with {len(frames)}/{len(idx)} frames"
                               + (f": {lines[-1]}" if lines else ""))
        gif_fps = max(0.5, result.fps * (len(idx) - 1) / (T - 1)) if T > 1 and len(idx) > 1 else result.fps
        _write_gif(path, frames, gif_fps)
    return len(idx)


def _viewer(world, w: int, h: int, floating: bool):
    dp = dart()
    viewer = dp.gui.osg.Viewer()
    viewer.addWorldNode(dp.gui.osg.WorldNode(world))
    viewer.setUpViewInWindow(0, 0, w, h)
    viewer.setUpwardsDirection(np.array([0.0, 0.0, 1.0]))
    target = np.array([0.0, 0.0, 0.25 if floating else -0.05])
    viewer.setCameraHomePosition(target + np.array([0.9, -0.9, 0.3]), target, np.array([0.0, 0.0, 1.0]))
    return viewer


def viewer_main(job_path: str) -> int:
    """Child process: draw each row of ``q.npy`` in DART's viewer window and grab it with Pillow."""
    job = json.loads(Path(job_path).read_text(encoding="utf-8"))
    dp = dart()
    from PIL import ImageGrab

    base: Optional[np.ndarray] = np.load(job["base"], allow_pickle=False) if job.get("base") else None
    skel = load_skeleton(Path(job["urdf"]).read_text(encoding="utf-8"), fixed_torso=base is None)
    didx = {d: i for i, d in enumerate(dof_names(skel))}
    Q, names = np.load(job["q"], allow_pickle=False), job["names"]
    world = dp.simulation.World()
    world.addSkeleton(skel)
    w, h = (int(v) for v in job["size"])
    viewer = _viewer(world, w, h, base is not None)
    q0 = np.asarray(skel.getPositions(), dtype=np.float64)
    for _ in range(3):  # let the window map and the camera settle
        viewer.frame()
    for k in range(Q.shape[0]):
        q = q0.copy()
        for c, nm in enumerate(names):
            if nm in didx:
                q[didx[nm]] = Q[k, c]
        if base is not None:
            q[:6] = base[k]
        skel.setPositions(q)
        viewer.frame()
        viewer.frame()
        ImageGrab.grab(bbox=(0, 0, w, h), xdisplay=os.environ.get("DISPLAY")).save(Path(job["out"]) / f"frame_{k:04d}.png")
    return 0
