"""haul plugin: a generic URDF humanoid (registry name ``urdf_humanoid``, config ``robot=urdf_humanoid``).

Importing this package has no side effect; haul calls :func:`haul_urdf_humanoid.plugin.register`
through the ``haul.plugins`` entry point.  The robot itself is
:class:`haul_urdf_humanoid.robot.UrdfHumanoid`.
"""
__version__ = "0.1.0"
