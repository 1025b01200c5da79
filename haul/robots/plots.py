"""Pictures of a robot performing a motion, drawn with matplotlib's Agg backend.

* :func:`robot_gif`: an animated GIF of the robot (a stick figure from its forward kinematics,
  torso fixed) next to the human skeleton it imitates (two 3-D subplots side by side).

matplotlib and Pillow are imported inside the functions; importing this module has no side
effects.  Every function writes the file (creating its folder) and returns its path.
"""
from __future__ import annotations

from pathlib import Path
from typing import List, Optional, Tuple, Union

import numpy as np

from haul.animation import as_float_array, cube_axes, sample_frames
from haul.skeleton.models import SHARED

__all__ = ["robot_gif", "robot_keypoints"]

PathLike = Union[str, Path]

#: Extra robot segments drawn beyond the shared-skeleton bones: (keypoint, link).
EXTRA_SEGMENTS: Tuple[Tuple[str, str], ...] = (
    ("wrist_l", "l_gripper"), ("wrist_r", "r_gripper"), ("ankle_l", "l_sole"), ("ankle_r", "r_sole"),
)


_np = as_float_array


def _side(name: str) -> str:
    n = name.lower()
    if n.endswith("_l") or n.startswith("l_"):
        return "tab:red"
    if n.endswith("_r") or n.startswith("r_"):
        return "tab:blue"
    return "0.2"


def robot_keypoints(robot, q) -> Tuple[np.ndarray, List[Tuple[str, np.ndarray, np.ndarray]]]:
    """The robot's stick figure for joint angles ``q``.

    Parameters
    ----------
    robot : NaoRobot or similar
        Needs ``forward(q) -> (T, 16, 3)``; ``transforms(q)`` (link -> (T, 4, 4)) adds the
        hands and soles when it has the links of :data:`EXTRA_SEGMENTS`.
    q : array-like or Tensor, shape (T, n_joints)

    Returns
    -------
    keypoints : ndarray, shape (T, 16, 3)
        Shared-skeleton keypoints in the torso frame (metres).
    extras : list of (name, start (T, 3), end (T, 3))
        Extra segments (wrist to gripper, ankle to sole).
    """
    K = _np(robot.forward(q))
    if K.ndim == 2:
        K = K[None]
    extras: List[Tuple[str, np.ndarray, np.ndarray]] = []
    if hasattr(robot, "transforms"):
        try:
            tf = robot.transforms(q)
        except Exception:  # noqa: BLE001 - the extras are decoration
            tf = {}
        for kp, link in EXTRA_SEGMENTS:
            if link in tf and kp in SHARED.joints:
                extras.append((link, K[:, SHARED.index(kp)], _np(tf[link])[:, :3, 3]))
    return K, extras


def _box(points: np.ndarray) -> Tuple[np.ndarray, float]:
    P = points.reshape(-1, 3)
    P = P[np.all(np.isfinite(P), axis=1)]
    if not len(P):
        return np.zeros(3), 1.0
    lo, hi = P.min(axis=0), P.max(axis=0)
    return 0.5 * (lo + hi), 0.5 * float(np.max(hi - lo)) * 1.05 + 1e-3


def _axes3d(fig, pos, centre, half, elev, azim, title):
    ax = cube_axes(fig, pos, centre, half, elev, azim)
    ax.tick_params(pad=0)
    from matplotlib.ticker import MaxNLocator

    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_major_locator(MaxNLocator(4))
    ax.set_title(title, fontsize=8)
    return ax


def robot_gif(
    path: PathLike,
    robot,
    q,
    human_positions=None,
    fps: float = 30.0,
    title: str = "",
    *,
    max_frames: int = 60,
    dpi: int = 80,
    size: float = 3.6,
    elev: float = 15.0,
    azim: float = -60.0,
    colors: int = 64,
) -> Path:
    """Animated GIF of the robot performing a motion, beside the human skeleton.

    Parameters
    ----------
    path : str or Path
        GIF to write.
    robot : NaoRobot or similar
        Drawn from ``robot.forward(q)`` (shared-skeleton keypoints in the torso frame, torso
        fixed) plus hands and soles from ``robot.transforms(q)`` when available.
    q : array-like or Tensor, shape (T, n_joints)
        Joint angles (radians) in ``robot.joint_names`` order, e.g. the output of
        ``NaoRobot.ik`` or the positions reached in playback.
    human_positions : array-like, shape (T, 16, 3), optional
        The human motion (shared skeleton, e.g. haul's normalised body frame), drawn in a second
        subplot on the left; same frames as ``q``.
    fps : float
        Frame rate of ``q``; the GIF plays in real time (its frame rate is reduced in
        proportion when frames are dropped).
    title : str
        Figure title (the frame index is appended).
    max_frames : int
        At most this many frames, sampled evenly (first and last kept), to keep the file small.
    dpi : int
    size : float
        Height of the figure and width of each subplot, in inches.
    elev, azim : float
        View angles of the 3-D axes.
    colors : int
        Size of the GIF's shared palette (0: matplotlib's own full-colour encoding).

    Returns
    -------
    Path
        Left limbs red, right limbs blue, trunk dark grey.

    Raises
    ------
    ValueError
        Wrong shapes, a ``human_positions`` of another length than ``q``, non-finite angles or
        a non-positive ``fps``.
    """
    Q, H, fps = _gif_inputs(robot, q, human_positions, fps)
    T = Q.shape[0]
    idx, gif_fps = sample_frames(T, max_frames, fps)
    K, extras = robot_keypoints(robot, Q[idx])  # only the frames drawn
    view = dict(dpi=dpi, size=size, elev=elev, azim=azim)
    frames = _render_frames(robot, K, extras, None if H is None else H[idx], idx, T, title, **view)
    return _save_gif(frames, path, gif_fps, colors)


def _gif_inputs(robot, q, human_positions, fps) -> Tuple[np.ndarray, Optional[np.ndarray], float]:
    """Validated ``q`` (T, n_joints), ``human_positions`` (T, 16, 3) or None, and ``fps``."""
    Q = _np(q)
    if Q.ndim != 2 or Q.shape[0] < 1:
        raise ValueError(f"robot_gif: q must have shape (T, n_joints), got {Q.shape}")
    n_joints = len(getattr(robot, "joint_names", ())) or Q.shape[1]
    if Q.shape[1] != n_joints:
        raise ValueError(f"robot_gif: q must have {n_joints} columns (robot.joint_names), got {Q.shape[1]}")
    if not np.all(np.isfinite(Q)):
        t, j = (int(v) for v in np.argwhere(~np.isfinite(Q))[0])
        raise ValueError(f"robot_gif: q has a non-finite value at frame {t}, column {j}")
    H = None
    if human_positions is not None:
        H = _np(human_positions)
        if H.ndim != 3 or H.shape[1:] != (SHARED.n_joints, 3):
            raise ValueError(f"robot_gif: human_positions must have shape (T, {SHARED.n_joints}, 3), got {H.shape}")
        if H.shape[0] != Q.shape[0]:
            raise ValueError(f"robot_gif: human_positions has {H.shape[0]} frames, q has {Q.shape[0]}")
    try:
        fps = float(fps)
    except (TypeError, ValueError):
        raise ValueError(f"robot_gif: fps must be a number, got {fps!r}") from None
    if not fps > 0:
        raise ValueError(f"robot_gif: fps must be positive, got {fps!r}")
    return Q, H, fps


def _render_frames(robot, K, extras, H, idx, T, title, *, dpi, size, elev, azim) -> list:
    """One PIL image per drawn frame: the human (when ``H`` is given) and the robot ``K``."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt
    from PIL import Image

    pts = [K.reshape(-1, 3)] + [np.concatenate([a, b]) for _, a, b in extras]
    r_centre, r_half = _box(np.concatenate(pts))
    panels = 2 if H is not None else 1
    fig = plt.figure(figsize=(size * panels, size), dpi=dpi)
    bones = SHARED.bones()
    drawn: List[Tuple[object, np.ndarray, List, object]] = []  # (axes, data (F,16,3), lines, dots)

    def stick(ax, lw, ms):
        lns = [ax.plot([], [], [], color=_side(SHARED.joints[c]), lw=lw, animated=True)[0] for _, c in bones]
        return lns, ax.plot([], [], [], "o", color="k", ms=ms, animated=True)[0]

    if H is not None:
        h_centre, h_half = _box(H)
        axh = _axes3d(fig, (1, 2, 1), h_centre, h_half, elev, azim, "human")
        drawn.append((axh, H, *stick(axh, 2.0, 2.0)))
    axr = _axes3d(fig, (1, panels, panels), r_centre, r_half, elev, azim,
                  f"{type(robot).__name__.replace('Robot', '') or 'robot'} (torso fixed)")
    drawn.append((axr, K, *stick(axr, 2.5, 2.5)))
    extra_lines = [axr.plot([], [], [], color=_side(name), lw=2.5, animated=True)[0] for name, _, _ in extras]
    if title:
        fig.suptitle(title, fontsize=9)
    counter = fig.text(0.99, 0.01, "", ha="right", va="bottom", fontsize=7, animated=True)

    # the axes do not move: draw them once, then only the animated artists on a copy (blitting)
    canvas = fig.canvas
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)
    frames = []
    try:
        for k in range(len(idx)):
            canvas.restore_region(background)
            for ax, X, lns, dots in drawn:
                for (p, c), ln in zip(bones, lns):
                    ln.set_data_3d([X[k, p, 0], X[k, c, 0]], [X[k, p, 1], X[k, c, 1]], [X[k, p, 2], X[k, c, 2]])
                    ax.draw_artist(ln)
                dots.set_data_3d(X[k, :, 0], X[k, :, 1], X[k, :, 2])
                ax.draw_artist(dots)
            for (_, a, b), ln in zip(extras, extra_lines):
                ln.set_data_3d([a[k, 0], b[k, 0]], [a[k, 1], b[k, 1]], [a[k, 2], b[k, 2]])
                axr.draw_artist(ln)
            counter.set_text(f"frame {int(idx[k]) + 1}/{T}")
            fig.draw_artist(counter)
            frames.append(Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3].copy()))
    finally:
        plt.close(fig)
    return frames


def _save_gif(frames: list, path: PathLike, gif_fps: float, colors: int) -> Path:
    """Write ``frames`` (PIL images) as a looping GIF, atomically (a temporary file, then renamed)."""
    from PIL import Image

    if colors:
        pal = frames[0].quantize(colors=min(max(int(colors), 2), 256), method=Image.Quantize.MEDIANCUT)
        frames = [pal] + [f.quantize(palette=pal, dither=Image.Dither.NONE) for f in frames[1:]]
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp.gif")
    try:
        frames[0].save(tmp, format="GIF", save_all=True, append_images=frames[1:], duration=int(round(1000 / gif_fps)),
                       loop=0)
        tmp.replace(out)
    finally:
        tmp.unlink(missing_ok=True)
    return out
