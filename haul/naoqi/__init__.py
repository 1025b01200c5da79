"""NAOqi: play haul's exported motions on a NAO through the ``qi`` package (LibQi), or on a simulated one.

* :mod:`haul.naoqi.validate` -- the one place that decides whether a motion may be sent to a NAO:
  joint names, position, velocity and acceleration limits, timing (:func:`check_call`,
  :func:`check_file`; refusals raise :class:`MotionRefused`).
* :mod:`haul.naoqi.client` -- ``task=perform``'s engine: load ``robot/*_naoqi.json`` files, check
  them, connect to ``ALMotion``, wake the robot up, check stiffness, ``angleInterpolation``, rest.
* :mod:`haul.naoqi.sim_server` -- a local qi session serving an ``ALMotion`` backed by haul's
  DART standing simulation (``python -m haul.naoqi.sim_server`` prints its endpoint).

``qi`` (an optional dependency: ``pip install haul[robot]``) is imported inside the functions that
need it; importing this package has no side effect.
"""
