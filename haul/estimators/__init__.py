"""haul as a library: scikit-learn-style estimators whose defaults are the app's.

* :class:`ActionRecognizer` — skeleton sequences → action labels (``fit``/``predict``/``score``);
* :class:`TrajectoryLearner` — demonstrations of one motion → its generalisation
  (``fit``/``partial_fit``/``generate``);
* :class:`RobotRetargeter` — generated joint positions → robot joint angles (``retarget``).

All take ``random_state``/``dtype``/``device`` where it matters, follow scikit-learn's conventions
(``get_params``/``set_params``, ``sklearn.base.clone``, ``fit`` returns ``self``) and read their
keyword defaults from :mod:`haul.schema`.
"""
from __future__ import annotations

from haul.estimators.recognizer import ActionRecognizer
from haul.estimators.robot import RobotRetargeter
from haul.estimators.trajectory import TrajectoryLearner

__all__ = ["ActionRecognizer", "RobotRetargeter", "TrajectoryLearner"]
