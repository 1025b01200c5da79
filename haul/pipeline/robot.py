"""Stage ``robot``: the generated joint positions → robot IK → playback → files a robot runs.

Inputs: ``state.generated``; ``cfg.robot``, ``cfg.playback``, ``cfg.trajectory.plot_classes``,
``cfg.device``.  Outputs: ``robot/<class>_naoqi.json|.csv|_q.npy|.gif``; ``metrics.robot``.
The work is :func:`haul.tasks.perform.perform`; this stage caches it by the generated
trajectories and that config (:mod:`haul.pipeline.cache`).
"""
from __future__ import annotations

import hashlib

import numpy as np

from haul.pipeline.cache import cached, config_part, digest
from haul.pipeline.state import State

REQUIRES = ("generated",)
PROVIDES = ()


def key(ctx, state: State) -> str:
    """Cache key: the generated trajectories (content) and the robot, playback and picture config."""
    cfg = ctx.cfg
    h = hashlib.sha256()
    for label, g in state.generated.items():
        h.update(repr((label, g["file_stem"], float(g["fps"]))).encode())
        h.update(np.ascontiguousarray(g["joints"], dtype=np.float32).tobytes())
    return digest("robot", h.hexdigest(), config_part(cfg.robot), config_part(cfg.playback),
                  int(cfg.trajectory.plot_classes), str(cfg.device))


def run(ctx, state: State) -> None:
    from haul.tasks.perform import perform

    if not ctx.cfg.robot.get("name") or not state.generated:
        return

    def compute():
        perform(ctx, state.generated)
        return {}, None

    cached(ctx, "robot", key(ctx, state), compute)
