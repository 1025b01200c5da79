"""What the stages of :mod:`haul.pipeline` hand to each other."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Set

import numpy as np
import torch


@dataclass
class State:
    """The stages' shared outputs; a stage fills the fields its ``PROVIDES`` names.

    Attributes
    ----------
    dataset : haul.data.dataset.Dataset
        The loaded records (stage ``load``).
    records_key : str
        Content hash of the records (their positions, labels, subjects, skeletons), the base of
        every cache key.
    positions : list of ndarray, each shape (T_i, 16, 3)
        Normalised shared-skeleton positions (stage ``preprocess``).
    extractor : callable
        The configured feature extractor (stage ``preprocess``).
    xi : list of Tensor, each shape (T_i, F, 3)
        Features of every record, when a later stage wants them (stage ``preprocess``).
    recognizer : haul.recognition.Recognizer
        Fitted on the training samples (stage ``labels``), or read from ``model.pt`` (stage ``model``).
    model : dict
        The ``model.pt`` payload (stage ``model``): it names the dataset source and skeleton the
        recognizer was trained on, which read the ``input`` recordings.
    generated : dict of str to dict
        ``{class: {"joints": ndarray (L, 16, 3), "fps": float, "file_stem": str}}`` (stage
        ``trajectories``), what the robot stage performs.
    wanted : set of str
        Fields some stage still to run requires (set by the orchestrator).
    """

    dataset: Any = None
    records_key: str = ""
    positions: Optional[List[np.ndarray]] = None
    extractor: Any = None
    xi: Optional[List[torch.Tensor]] = None
    recognizer: Any = None
    model: Optional[Dict[str, Any]] = None
    generated: Dict[str, Dict] = field(default_factory=dict)
    wanted: Set[str] = field(default_factory=set)
