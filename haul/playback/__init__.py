"""Playback of robot joint trajectories in a simulator (registry kind ``playback``).

* ``dart`` -- :class:`haul.playback.dart.DartPlayback`: the robot's URDF loaded with dartpy
  (DART 6.x), torso welded to the world, the joint trajectory replayed kinematically or by
  velocity-commanded servos stepping a :class:`dartpy.simulation.World`; reports tracking error,
  joint-limit violations and timing (:class:`haul.playback.dart.PlaybackResult`).

The ``none`` option of the ``playback`` config group is a config with ``name: null`` (the stage
is skipped); it registers nothing.  Importing this package has no side effect (dartpy is imported
inside the methods that need it); :func:`register` adds the players to a registry.
"""
from __future__ import annotations


def register(reg) -> None:
    """Add the players to ``reg.playback`` (``dart``)."""
    from haul.playback.dart import DartPlayback

    reg.playback.add("dart", DartPlayback)
