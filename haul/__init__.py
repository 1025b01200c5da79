"""haul: human activity unified learning.

Learn action labels and motion trajectories from 3D human skeleton data with one shared
GMM representation, and perform the motion on a humanoid robot.  As a library:
:class:`ActionRecognizer`, :class:`TrajectoryLearner` and :class:`RobotRetargeter`
(imported on first use, so ``import haul`` stays light).
"""
__version__ = "0.1.0"

__all__ = ["ActionRecognizer", "RobotRetargeter", "TrajectoryLearner", "__version__"]


def __getattr__(name):
    if name in ("ActionRecognizer", "RobotRetargeter", "TrajectoryLearner"):
        from haul import estimators

        return getattr(estimators, name)
    raise AttributeError(f"module 'haul' has no attribute {name!r}")


def __dir__():
    return sorted(__all__)
