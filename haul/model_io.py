"""Saving and loading a fitted recognition model (encoder settings + state, classifier, preprocessing)."""
from __future__ import annotations

import io
import pickle
from pathlib import Path
from typing import Any, Dict

import torch

from haul.errors import HaulError
from haul.io import atomic_write_bytes

MODEL_FORMAT = "haul-model"
MODEL_VERSION = 1


def save_model(path: Path, payload: Dict[str, Any]) -> Path:
    """Write ``payload`` (plus format and version) atomically with ``torch.save``.

    The classifier is pickled into bytes so the file reloads with the same scikit-learn.
    """
    data = dict(payload, format=MODEL_FORMAT, version=MODEL_VERSION)
    data["classifier"] = pickle.dumps(payload["classifier"])
    buf = io.BytesIO()
    torch.save(data, buf)
    return atomic_write_bytes(path, buf.getvalue())


def load_model(path: Path) -> Dict[str, Any]:
    """Read a file written by :func:`save_model`; other files say what they are not."""
    path = Path(path)
    if not path.is_file():
        raise HaulError(f"config key 'model': {path} does not exist; expected a model.pt from a haul run folder")
    try:
        data = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:
        raise HaulError(f"{path}: not a haul model file ({type(exc).__name__}: {exc})") from None
    if not isinstance(data, dict) or data.get("format") != MODEL_FORMAT:
        raise HaulError(f"{path}: not a haul model file (no '{MODEL_FORMAT}' format tag)")
    if data.get("version") != MODEL_VERSION:
        raise HaulError(f"{path}: haul model format version {data.get('version')}, this haul reads version {MODEL_VERSION}")
    data["classifier"] = pickle.loads(data["classifier"])
    return data
