"""The core's own components, added explicitly to a :class:`haul.registry.Registries`.

Each package or module that defines components has a ``register(reg)`` function; this module
calls them in one place, so importing any module has no side effect.
"""
from __future__ import annotations


def register(reg) -> None:
    """Add every built-in component to ``reg`` (skeleton sources, models, features, ...)."""
    from haul import align, features, playback, robots
    from haul.classifiers import linear, nbnn, svm
    from haul.data import synthetic
    from haul.data.sources import kinect, mocap, ntu
    from haul.encoders import fisher, gmm
    from haul.skeleton import models

    for module in (synthetic, kinect, mocap, ntu, models, features, align, gmm, fisher, svm, linear, nbnn, robots, playback):
        module.register(reg)
