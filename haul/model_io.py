"""Saving and loading fitted models (``model.pt``, ``trajectories.pt``) without ever running code.

Why the files hold tensors and plain data only
----------------------------------------------
People share ``model.pt`` files, and a file that is unpickled can run whatever a crafted
``__reduce__`` names before any check of ours looks at it.  So no haul file is a pickle: it is
a zip archive of ``haul.json`` (the structure: str, int, float, bool, None, lists and str-keyed
dicts, with tensors as references) and one ``.npy`` per tensor, read back with :mod:`json` and
``numpy.load(allow_pickle=False)``.  Nothing in the loading path can import or call anything.
Files of older haul versions (``torch.save`` archives, whose ``data.pkl`` is a pickle) are
refused with a reason, never unpickled.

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

import base64
import io
import json
import zipfile
from pathlib import Path
from typing import Any, Dict, Iterable, Mapping, Optional

import numpy as np
import torch

from haul.errors import HaulError
from haul.io import atomic_write_bytes

MODEL_FORMAT = "haul-model"
#: The format tag of a trajectory models file (:class:`haul.imitation.TrajectoryLearner`)
TRAJECTORY_FORMAT = "haul-trajectories"
#: haul's file kinds by their format tag: what a file given for another kind is instead
KNOWN_FORMATS = {
    MODEL_FORMAT: "a haul recognizer model (a run's model.pt, for task=classify and task=stream)",
    TRAJECTORY_FORMAT: "haul trajectory models (a run's trajectories.pt, for task=imitate)",
}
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
    """``v`` as tensors and plain data that :func:`save_tensors` writes.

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


_MANIFEST = "haul.json"


class PickleArchive(ValueError):
    """A ``torch.save`` archive: its ``data.pkl`` is a pickle, which haul refuses to read."""


def _tensor_bytes(t: torch.Tensor) -> bytes:
    buf = io.BytesIO()
    np.save(buf, (t.view(torch.int16) if t.dtype == torch.bfloat16 else t).numpy(), allow_pickle=False)
    return buf.getvalue()


def save_tensors(path: Path, data: Any) -> Path:
    """Write ``data`` (see :func:`to_plain`) atomically as ``haul.json`` plus one ``.npy`` per tensor."""
    tensors = []

    def ref(v):
        if isinstance(v, torch.Tensor):
            tensors.append(v)
            return {"__haul__": "tensor", "i": len(tensors) - 1, "dtype": str(v.dtype).replace("torch.", "")}
        if isinstance(v, bytes):
            return {"__haul__": "bytes", "v": base64.b64encode(v).decode("ascii")}
        if isinstance(v, dict):
            return {k: ref(x) for k, x in v.items()}
        if isinstance(v, list):
            return [ref(x) for x in v]
        return v

    tree = ref(to_plain(data))
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as z:
        z.writestr(_MANIFEST, json.dumps(tree))
        for i, t in enumerate(tensors):
            z.writestr(f"tensors/{i}.npy", _tensor_bytes(t))
    return atomic_write_bytes(path, buf.getvalue())


def read_plain(path: Path) -> Any:
    """The plain data of a file written by :func:`save_tensors` (tensors as tensors), unchecked.

    Raises :class:`PickleArchive` for a ``torch.save`` archive (a pickle: refused, not read), and the
    errors of :mod:`zipfile`, :mod:`json` and :func:`numpy.load` for anything else that is not
    such a file.
    """
    with zipfile.ZipFile(path) as z:
        names = set(z.namelist())
        if _MANIFEST not in names:
            if any(n.endswith("data.pkl") for n in names):
                raise PickleArchive(f"{path}: a torch.save archive (a pickle)")
            raise ValueError(f"no {_MANIFEST}")
        tree = json.loads(z.read(_MANIFEST))

        def deref(v):
            if isinstance(v, dict):
                tag = v.get("__haul__")
                if tag == "tensor":
                    a = np.load(io.BytesIO(z.read(f"tensors/{int(v['i'])}.npy")), allow_pickle=False)
                    t = torch.from_numpy(np.array(a))
                    return t.view(torch.bfloat16) if v.get("dtype") == "bfloat16" else t
                if tag == "bytes":
                    return base64.b64decode(v["v"])
                return {k: deref(x) for k, x in v.items()}
            if isinstance(v, list):
                return [deref(x) for x in v]
            return v

        return deref(tree)


def _mentions(path: Path, tag: str) -> bool:
    """Whether a ``torch.save`` archive's pickle names ``tag`` (read as bytes, never unpickled)."""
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
    """Read a file written by :func:`save_tensors` (:func:`read_plain`: no pickle, no code).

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
        One line: not such a file, a pickle (refused), another version, missing keys.
    """
    path = Path(path)
    try:
        raw = read_plain(path)
    except Exception as exc:  # a pickle, not a zip, truncated, bad JSON, ...
        if isinstance(exc, PickleArchive) or _is_pickle(path):
            if _mentions(path, fmt):
                raise HaulError(f"{path}: refused: a {what} in a pickle, as older haul versions wrote them; haul never "
                                "unpickles (that could run code): train again with this haul") from None
            raise HaulError(f"{path}: refused: not a {what} but a pickle, which could run code when loaded "
                            "(haul reads only its own tensors-and-plain-data files)") from None
        first = (str(exc).strip().splitlines() or [""])[0][:200]
        raise HaulError(f"{path}: not a {what} ({type(exc).__name__}: {first})") from None
    if not isinstance(raw, dict) or raw.get("format") != fmt:
        other = KNOWN_FORMATS.get(raw.get("format")) if isinstance(raw, dict) else None
        raise HaulError(f"{path}: not a {what} " + (f"but {other}" if other else f"(no '{fmt}' format tag)"))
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


def _is_pickle(path: Path) -> bool:
    """Whether the file starts as a pickle does (protocol 2+ opcode), read as bytes."""
    try:
        with open(path, "rb") as f:
            head = f.read(2)
    except OSError:
        return False
    return len(head) == 2 and head[0] == 0x80 and 2 <= head[1] <= 5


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
