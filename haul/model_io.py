"""Saving and loading fitted models (``model.pt``, ``trajectories.pt``) without ever running code.

Why the files hold tensors and plain data only
----------------------------------------------
People share ``model.pt`` files.  A pickle (and ``torch.load(weights_only=False)``, which is a
pickle) runs whatever a crafted file's ``__reduce__`` names, before any check of ours can look
at it.  So every haul model file is written by :func:`torch.save` from tensors, str, int, float,
bool, None, lists and str-keyed dicts, and read back with ``torch.load(weights_only=True)``,
whose unpickler refuses every other global: a file with a payload is refused, never executed.

The SVM is stored as its fitted arrays (support vectors, dual coefficients, intercepts, the
support indices per class, the resolved gamma, the class labels, the scaler's mean and scale)
and rebuilt into a scikit-learn ``SVC`` by setting exactly those attributes.  We chose this over
``skops.io``: it needs no new dependency, keeps one file format and one loader for every haul
model (the encoder and trajectory states are tensors already), and the set of attributes we set
is a fixed allowlist here rather than a list of trusted types to review at each load.  A test
checks that the rebuilt SVC predicts exactly as the fitted one does.  The price is that a
scikit-learn release that renames these private attributes needs this list updated; the file
records the scikit-learn version it was written with.
"""
from __future__ import annotations

import io
import pickle
import warnings
from pathlib import Path
from typing import Any, Dict, Iterable, Mapping, Optional

import numpy as np
import torch

from haul.errors import HaulError
from haul.io import atomic_write_bytes

MODEL_FORMAT = "haul-model"
#: 1: classifier pickled (unsafe, refused); 2: classifier as arrays, dataset recorded.
MODEL_VERSION = 2
MODEL_KEYS = ("config", "classifier", "classes", "encoder")

# Fitted SVC / StandardScaler attributes that are set on rebuild: a fixed allowlist.
_SVC_ATTRS = ("_sparse", "n_features_in_", "class_weight_", "classes_", "_effective_probability", "_gamma",
              "support_", "support_vectors_", "_n_support", "dual_coef_", "intercept_", "_probA", "_probB",
              "fit_status_", "_num_iter", "shape_fit_", "_intercept_", "_dual_coef_", "n_iter_")
_SVC_REQUIRED = ("classes_", "_gamma", "support_", "support_vectors_", "_n_support", "_dual_coef_", "_intercept_",
                 "shape_fit_")
_SCALER_ATTRS = ("n_features_in_", "n_samples_seen_", "mean_", "var_", "scale_")
_SVM_PARAMS = ("C", "gamma", "gamma_factor", "grid_search", "C_grid", "gamma_grid", "random_state")


# -- plain encoding ---------------------------------------------------------------------------
def to_plain(v: Any) -> Any:
    """``v`` as tensors and plain data that ``torch.load(weights_only=True)`` reads back.

    numpy arrays become tensors (string arrays lists of str), tuples and numpy scalars are
    tagged or converted, dict keys must be strings.
    """
    if isinstance(v, np.ndarray):
        if v.dtype.kind in "US":
            return {"__haul__": "str_array", "v": [str(x) for x in v.tolist()]}
        if v.dtype.kind == "O":
            raise HaulError(f"cannot store an object array ({v.shape}) in a haul model file")
        return {"__haul__": "ndarray", "v": torch.from_numpy(np.ascontiguousarray(v).copy())}
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, torch.Tensor):
        return v.detach().cpu().clone()
    if isinstance(v, tuple):
        return {"__haul__": "tuple", "v": [to_plain(x) for x in v]}
    if isinstance(v, list):
        return [to_plain(x) for x in v]
    if isinstance(v, Mapping):
        out = {}
        for k, x in v.items():
            if not isinstance(k, str):
                raise HaulError(f"cannot store a non-string key {k!r} in a haul model file")
            out[k] = to_plain(x)
        return out
    if v is None or isinstance(v, (str, bool, int, float, bytes)):
        return v
    if isinstance(v, Path):
        return str(v)
    raise HaulError(f"cannot store a {type(v).__name__} in a haul model file (tensors and plain data only)")


def from_plain(v: Any) -> Any:
    """Inverse of :func:`to_plain` (tensors stay tensors unless tagged as numpy arrays)."""
    if isinstance(v, dict):
        tag = v.get("__haul__")
        if tag == "ndarray":
            return v["v"].numpy()
        if tag == "str_array":
            return np.asarray(v["v"], dtype=str)
        if tag == "tuple":
            return tuple(from_plain(x) for x in v["v"])
        return {k: from_plain(x) for k, x in v.items()}
    if isinstance(v, list):
        return [from_plain(x) for x in v]
    return v


def save_tensors(path: Path, data: Mapping[str, Any]) -> Path:
    """Write ``data`` (see :func:`to_plain`) atomically with :func:`torch.save`."""
    buf = io.BytesIO()
    torch.save(to_plain(data), buf)
    return atomic_write_bytes(path, buf.getvalue())


def _mentions(path: Path, tag: str) -> bool:
    """Whether the file's pickle names ``tag`` (read as bytes, never unpickled)."""
    import zipfile

    try:
        with zipfile.ZipFile(path) as z:
            data = b"".join(z.read(n) for n in z.namelist() if n.endswith("data.pkl"))
    except (zipfile.BadZipFile, OSError, KeyError):
        try:
            data = Path(path).read_bytes()[:1 << 20]
        except OSError:
            return False
    return tag.encode() in data


def load_tensors(path: Path, *, what: str, fmt: str, version: int, required: Iterable[str] = (),
                 older: Optional[Dict[int, str]] = None) -> Dict[str, Any]:
    """Read a file written by :func:`save_tensors` with ``torch.load(weights_only=True)``.

    Parameters
    ----------
    path : Path
    what : str
        What the file is, for messages (``"haul model file"``).
    fmt, version : str, int
        The ``format`` tag and ``version`` the file must carry.
    required : iterable of str
        Keys that must be present.
    older : dict of int to str, optional
        Why a known older version cannot be read (shown to the user).

    Raises
    ------
    haul.errors.HaulError
        One line: not such a file, a file that would run code, another version, missing keys.
    """
    path = Path(path)
    try:
        with warnings.catch_warnings():  # torch warns about foreign pickle protocols before refusing them
            warnings.simplefilter("ignore")
            raw = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        lines = [ln.strip() for ln in str(exc).splitlines() if "Unsupported" in ln or "WeightsUnpickler error" in ln]
        why = (lines[0].replace("WeightsUnpickler error: ", "") if lines else "not tensors and plain data")
        why = why.split(" by default")[0][:200]
        if _mentions(path, fmt):
            raise HaulError(f"{path}: refused: a {what} that holds Python objects ({why}); older haul versions wrote "
                            "such files and they cannot be loaded without running code: train again with this haul") from None
        raise HaulError(f"{path}: refused: not a {what}, or one that would run code when loaded "
                        f"(only tensors and plain data are read; {why})") from None
    except Exception as exc:  # truncated, not a zip/torch file, ...
        first = (str(exc).strip().splitlines() or [""])[0][:200]
        raise HaulError(f"{path}: not a {what} ({type(exc).__name__}: {first})") from None
    if not isinstance(raw, dict) or raw.get("format") != fmt:
        raise HaulError(f"{path}: not a {what} (no '{fmt}' format tag)")
    got = raw.get("version")
    if got != version:
        why = (older or {}).get(got) if isinstance(got, int) else None
        raise HaulError(f"{path}: {what} format version {got!r}; this haul reads version {version}"
                        + (f" ({why})" if why else ""))
    missing = [k for k in required if k not in raw]
    if missing:
        raise HaulError(f"{path}: {what} lacks {', '.join(map(repr, missing))}; it is damaged or was not written by haul")
    try:
        return from_plain(raw)
    except (KeyError, AttributeError, TypeError) as exc:
        raise HaulError(f"{path}: damaged {what} ({type(exc).__name__}: {exc})") from None


# -- the SVM as arrays --------------------------------------------------------------------------
def _attrs(obj: Any, names: Iterable[str]) -> Dict[str, Any]:
    d = vars(obj)
    return {n: d[n] for n in names if n in d}


def svc_state(svc) -> Dict[str, Any]:
    """A fitted ``sklearn.svm.SVC`` as its hyper-parameters and fitted arrays."""
    return {"params": {k: v for k, v in svc.get_params().items() if k != "probability"},
            "fitted": _attrs(svc, _SVC_ATTRS)}


def svc_from_state(state: Mapping[str, Any]):
    """Rebuild a fitted ``SVC`` from :func:`svc_state` by setting the allowlisted attributes."""
    from sklearn.svm import SVC

    svc = SVC(**dict(state["params"]))
    fitted = dict(state["fitted"])
    missing = [k for k in _SVC_REQUIRED if k not in fitted]
    if missing:
        raise KeyError(f"SVC arrays {', '.join(missing)}")
    for k in _SVC_ATTRS:
        if k in fitted:
            setattr(svc, k, fitted[k])
    return svc


def classifier_state(clf) -> Dict[str, Any]:
    """A fitted classifier as plain data: the SVM's arrays, or a plugin's ``state_dict()``."""
    from sklearn import __version__ as skv
    from sklearn.pipeline import Pipeline

    from haul.classifiers.svm import SVMClassifier

    if isinstance(clf, SVMClassifier):
        pipe = clf.model_
        if not isinstance(pipe, Pipeline) or len(pipe.steps) != 2:
            raise HaulError("the SVM classifier is not fitted; nothing to save")
        return {"kind": "svm", "sklearn": skv, "params": {k: getattr(clf, k) for k in _SVM_PARAMS},
                "best_params": dict(clf.best_params_), "scaler": _attrs(pipe[0], _SCALER_ATTRS),
                "scaler_params": pipe[0].get_params(), "svc": svc_state(pipe[-1])}
    if callable(getattr(clf, "state_dict", None)) and callable(getattr(type(clf), "from_state_dict", None)):
        return {"kind": "state_dict", "state": clf.state_dict()}
    raise HaulError(f"classifier {type(clf).__name__} cannot be saved safely: it needs state_dict() and "
                    "from_state_dict() returning tensors and plain data")


def classifier_from_state(state: Mapping[str, Any], name: str):
    """Inverse of :func:`classifier_state`; ``name`` is the registered classifier name."""
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    from haul.classifiers.svm import SVMClassifier

    if state.get("kind") == "svm":
        p = dict(state["params"])
        clf = SVMClassifier(**p)
        scaler = StandardScaler(**dict(state.get("scaler_params", {})))
        for k, v in dict(state["scaler"]).items():
            if k in _SCALER_ATTRS:
                setattr(scaler, k, v)
        clf.model_ = make_pipeline(scaler, svc_from_state(state["svc"]))
        clf.best_params_ = dict(state.get("best_params", {}))
        return clf
    if state.get("kind") == "state_dict":
        from haul.registry import get_registries

        return get_registries().classifiers.get(name).from_state_dict(state["state"])
    raise KeyError(f"classifier kind {state.get('kind')!r}")


# -- model.pt -----------------------------------------------------------------------------------
def save_model(path: Path, payload: Dict[str, Any], *, dataset: Optional[Mapping[str, Any]] = None,
               skeleton: Optional[str] = None) -> Path:
    """Write a recognition model (:meth:`haul.recognition.Recognizer.payload`) as tensors and plain data.

    Parameters
    ----------
    path : Path
    payload : dict
        ``config``, ``classifier`` (a fitted classifier object), ``classes``, ``encoder``, ...
    dataset : mapping, optional
        The ``dataset`` config it was trained on (``source``, ``name``, ``options``, ...), so that
        ``task=classify`` reads new recordings with the same source without ``+dataset``.
    skeleton : str, optional
        The source's skeleton layout of the training records (``kinect20``, ``mocap31``).
    """
    from omegaconf import OmegaConf

    data = dict(payload, format=MODEL_FORMAT, version=MODEL_VERSION)
    data["classifier"] = classifier_state(payload["classifier"])
    if dataset is not None:
        d = OmegaConf.to_container(dataset, resolve=True) if OmegaConf.is_config(dataset) else dict(dataset)
        d.pop("root", None)  # the training root is not needed to read new files, and may be private
        data["dataset"] = d
    data["skeleton"] = skeleton
    return save_tensors(path, data)


def load_model(path: Path) -> Dict[str, Any]:
    """Read a file written by :func:`save_model`; no code in the file can run.

    Returns
    -------
    dict
        The payload with ``classifier`` rebuilt, plus ``dataset`` and ``skeleton`` (or None).
    """
    path = Path(path)
    if not path.is_file():
        raise HaulError(f"config key 'model': {path} does not exist; expected a model.pt from a haul run folder")
    data = load_tensors(path, what="haul model file", fmt=MODEL_FORMAT, version=MODEL_VERSION, required=MODEL_KEYS,
                        older={1: "written by an older haul that pickled the classifier, which cannot be loaded "
                                  "safely; train it again with this haul"})
    try:
        name = str(data["config"]["classifier"]["name"])
        data["classifier"] = classifier_from_state(data["classifier"], name)
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise HaulError(f"{path}: damaged haul model file (classifier: {type(exc).__name__}: {exc})") from None
    data.setdefault("dataset", None)
    data.setdefault("skeleton", None)
    return data
