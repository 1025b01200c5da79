"""Playback of robot joint trajectories in a simulator (registry kind ``playback``).

* ``dart`` -- :class:`haul.playback.dart.DartPlayback`: the robot's URDF loaded with dartpy
  (DART 6.x); by default a free-standing robot on a ground plane (``standing``,
  :mod:`haul.playback.standing`), or the torso welded (``fixed``), or kinematic replay; the joints
  follow force-limited velocity servos (:mod:`haul.playback.servo`) stepping a
  :class:`dartpy.simulation.World`; reports falls, tilt, foot slip, tracking error, joint-limit
  violations and timing (:class:`haul.playback.dart.PlaybackResult`, :mod:`haul.playback.metrics`);
  GIFs through :mod:`haul.playback.viewer`.

The ``none`` option of the ``playback`` config group is a config with ``name: null`` (the stage
is skipped); it registers nothing.  Importing this package has no side effect (dartpy is imported
inside the methods that need it); :func:`register` adds the players to a registry.
"""
from __future__ import annotations


def register(reg) -> None:
    """Add the players to ``reg.playback`` (``dart``)."""
    from haul.playback.dart import DartPlayback

    reg.playback.add("dart", DartPlayback)
