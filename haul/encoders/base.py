"""The interface every encoder implements (GMM here; HMM, DMP, ... as plugins).

An encoder turns the feature sequences of many samples into fixed-length representations:
it fits one model per (sample, feature) on the points ``(t, ξ)`` — normalised time and the
3-D limb-difference vector — and exposes the fitted parameters as one vector per sample
(the rows of Fig. 5 of the paper), plus the likelihood of sequences under fitted models.

Data layout
-----------
``X : Tensor, shape (B, T, F, 3)``
    ``B`` samples padded to ``T`` frames, ``F`` features, 3-D vectors ξ.  Frames at or after
    ``lengths[b]`` are padding and are ignored (they may hold anything, NaN included).
``lengths : Tensor of int, shape (B,)``
    Valid frames per sample.
``times : Tensor, shape (B, T)``, optional
    Normalised time of every frame, in ``[0, 1]``; default ``linspace(0, 1, lengths[b])``
    over the valid frames (0 for a sample of length 1).

An implementation must
----------------------
* set the class attribute :attr:`name` (its registry name) and :attr:`parts` (the part names
  :meth:`representation` accepts), and implement :meth:`fit_many`, :meth:`part_size`,
  :meth:`representation`, :meth:`log_likelihood` and :meth:`load_state_dict`;
* accept ``K``, ``random_state``, ``dtype``, ``device`` and its own options as keywords in
  ``__init__`` (the Hydra ``encoder`` group passes its keys there), and report them all in
  :meth:`config`, so that ``cls(**state["config"])`` rebuilds an equivalent unfitted encoder;
* keep everything it needs to score and to build representations in :meth:`state_dict`
  under ``"tensors"`` as plain CPU tensors.

Registering: a module-level ``register(reg)`` doing ``reg.encoders.add(name, cls)``; nothing
happens at import time.
"""
from __future__ import annotations

import abc
from typing import Any, Dict, Optional, Sequence, Tuple, Union

import numpy as np
import torch

from haul.mixture.kernels import as_dtype, dtype_name

__all__ = ["Encoder", "STATE_FORMAT_VERSION", "check_batch", "default_times", "sequence_points"]

#: Version of the :meth:`Encoder.state_dict` layout; bumped on incompatible changes.
STATE_FORMAT_VERSION = 1

TensorLike = Union[torch.Tensor, np.ndarray]


# the one dtype parser (haul.mixture.kernels), under the names this module always used
_dtype_name, _as_dtype = dtype_name, as_dtype


def default_times(lengths: TensorLike, T: int, *, dtype=torch.float32, device="cpu") -> torch.Tensor:
    """Normalised time ``linspace(0, 1, lengths[b])`` on the valid frames, 1 on the padding.

    Parameters
    ----------
    lengths : Tensor of int, shape (B,)
    T : int
        Padded length.

    Returns
    -------
    Tensor, shape (B, T)
    """
    L = torch.as_tensor(lengths, device=device).to(torch.float64)
    frame = torch.arange(T, device=device, dtype=torch.float64)[None]
    t = frame / (L[:, None] - 1.0).clamp_min(1.0)
    return t.clamp_(0.0, 1.0).to(dtype)


def check_batch(
    X: TensorLike,
    lengths: TensorLike,
    *,
    dtype: Optional[torch.dtype] = None,
    device: Union[str, torch.device, None] = None,
) -> Tuple[torch.Tensor, torch.Tensor]:
    """Validate a padded feature batch and its lengths.

    Parameters
    ----------
    X : Tensor, shape (B, T, F, 3)
    lengths : Tensor of int, shape (B,)
    dtype, device : optional
        Convert ``X`` (and ``lengths``) to these; default: keep them.

    Returns
    -------
    X : Tensor, shape (B, T, F, 3)
    lengths : LongTensor, shape (B,)
    """
    X = torch.as_tensor(X)
    X = X.to(device=device if device is not None else X.device, dtype=dtype if dtype is not None else X.dtype)
    if X.dim() != 4 or X.shape[-1] != 3:
        raise ValueError(f"X must have shape (B, T, F, 3), got {tuple(X.shape)}")
    B, T = X.shape[:2]
    lengths = torch.as_tensor(lengths, device=X.device).to(torch.long).flatten()
    if lengths.numel() != B:
        raise ValueError(f"lengths has {lengths.numel()} entries for {B} samples")
    if bool((lengths < 0).any()) or bool((lengths > T).any()):
        raise ValueError(f"lengths must lie in [0, {T}]")
    return X, lengths


def sequence_points(
    X: TensorLike,
    lengths: TensorLike,
    times: Optional[TensorLike] = None,
    *,
    dtype: torch.dtype = torch.float32,
    device: Union[str, torch.device] = "cpu",
) -> Tuple[torch.Tensor, torch.Tensor, Tuple[int, int]]:
    """The points ``(t, ξ)`` of every (sample, feature), one row per model.

    Parameters
    ----------
    X : Tensor, shape (B, T, F, 3)
    lengths : Tensor of int, shape (B,)
    times : Tensor, shape (B, T), optional
        Default :func:`default_times`.

    Returns
    -------
    P : Tensor, shape (B * F, T, 4)
        Row ``b * F + f`` holds ``(t, ξ_x, ξ_y, ξ_z)`` of feature ``f`` of sample ``b``.
    mask : Tensor of bool, shape (B * F, T)
        Valid frames.
    (B, F) : tuple of int
    """
    X, lengths = check_batch(X, lengths, dtype=dtype, device=device)
    B, T, F, _ = X.shape
    if times is None:
        t = default_times(lengths, T, dtype=dtype, device=device)
    else:
        t = torch.as_tensor(times).to(device, dtype)
        if t.shape != (B, T):
            raise ValueError(f"times must have shape {(B, T)}, got {tuple(t.shape)}")
    valid = torch.arange(T, device=device)[None] < lengths[:, None]  # (B, T)
    xi = X.permute(0, 2, 1, 3)  # (B, F, T, 3)
    tt = t[:, None, :, None].expand(B, F, T, 1)
    P = torch.cat([tt, xi], dim=-1).reshape(B * F, T, 4)
    mask = valid[:, None, :].expand(B, F, T).reshape(B * F, T)
    return P, mask, (B, F)


class Encoder(abc.ABC):
    """Encodes every (sample, feature) sequence by a fitted model; see the module docstring.

    Parameters
    ----------
    K : int
        Size of each model (components, states, basis functions, ...).
    random_state : int or None
        Seed of any randomness in fitting.
    dtype : torch.dtype or str
        ``float32`` or ``float64``.
    device : str or torch.device
    **options
        Encoder-specific settings; unknown keys are an error, except ``name`` equal to the
        class's :attr:`name` (so a whole ``encoder`` config group can be passed as keywords).

    Attributes
    ----------
    n_samples_ : int
        ``B`` of the last :meth:`fit_many` (or loaded state).
    n_features_ : int
        ``F`` of the last :meth:`fit_many`.
    """

    #: Registry name.
    name: str = ""
    #: Part names :meth:`representation` accepts, in their canonical order.
    parts: Tuple[str, ...] = ("means",)

    def __init__(
        self,
        K: int = 10,
        *,
        random_state: Optional[int] = 0,
        dtype: Union[torch.dtype, str] = torch.float32,
        device: Union[str, torch.device] = "cpu",
        **options: Any,
    ) -> None:
        if options.get("name", self.name) == self.name:
            options.pop("name", None)
        if options:
            raise TypeError(f"encoder {self.name!r}: unknown options {sorted(options)}")
        if int(K) < 1:
            raise ValueError(f"encoder {self.name!r}: K must be >= 1, got {K}")
        self.K = int(K)
        self.random_state = None if random_state is None else int(random_state)
        self.dtype = _as_dtype(dtype)
        self.device = torch.device(device)

    # ------------------------------------------------------------------ to implement
    @abc.abstractmethod
    def fit_many(self, X: TensorLike, lengths: TensorLike, times: Optional[TensorLike] = None) -> "Encoder":
        """Fit one model per (sample, feature) on the points ``(t, ξ)`` (``D = 4``).

        Parameters
        ----------
        X : Tensor, shape (B, T, F, 3)
        lengths : Tensor of int, shape (B,)
        times : Tensor, shape (B, T), optional

        Returns
        -------
        self
        """

    @abc.abstractmethod
    def part_size(self, part: str) -> int:
        """Number of values one feature contributes to the representation for ``part``."""

    @abc.abstractmethod
    def representation(self, parts: Optional[Sequence[str]] = None) -> torch.Tensor:
        """One fixed-length vector per fitted sample.

        Parameters
        ----------
        parts : sequence of str, optional
            Which parameter groups to include, from :attr:`parts`.

        Returns
        -------
        Tensor, shape (B, R) with ``R = representation_size(parts)``
            Feature-major: feature 0's parts (in the given order), then feature 1's, ...
        """

    @abc.abstractmethod
    def log_likelihood(
        self,
        X: TensorLike,
        lengths: TensorLike,
        times: Optional[TensorLike] = None,
        *,
        models: Optional[TensorLike] = None,
    ) -> torch.Tensor:
        """Mean log-likelihood per valid point of every (sample, feature).

        Parameters
        ----------
        X : Tensor, shape (B', T, F, 3)
        lengths : Tensor of int, shape (B',)
        times : Tensor, shape (B', T), optional
        models : Tensor of int64, shape (B',), optional
            Fitted sample whose models score each sample; default ``arange(B')``.

        Returns
        -------
        Tensor, shape (B', F)
        """

    @abc.abstractmethod
    def load_state_dict(self, state: Dict[str, Any]) -> "Encoder":
        """Restore the fitted state saved by :meth:`state_dict`; returns ``self``."""

    # ------------------------------------------------------------------------ shared
    def representation_size(self, parts: Optional[Sequence[str]] = None) -> int:
        """Length ``R`` of :meth:`representation` for ``parts`` and the fitted ``F``.

        Before fitting, the size per feature (``F = 1``) is returned.
        """
        parts = getattr(self, "default_parts", ("means",)) if parts is None else tuple(parts)
        self._check_parts(parts)
        F = getattr(self, "n_features_", 1)
        return int(F * sum(self.part_size(p) for p in parts))

    def config(self) -> Dict[str, Any]:
        """Constructor keywords as plain values (``dtype`` as a string)."""
        return {
            "K": self.K,
            "random_state": self.random_state,
            "dtype": _dtype_name(self.dtype),
            "device": str(self.device),
        }

    def state_dict(self) -> Dict[str, Any]:
        """Everything needed to rebuild the fitted encoder.

        Returns
        -------
        dict
            ``{"encoder": name, "format_version": int, "config": dict of plain values,
            "n_samples": B, "n_features": F, "tensors": dict of CPU tensors}`` (``tensors``
            and the sizes are absent before fitting).  Plain data for
            :func:`haul.model_io.save_tensors`.
        """
        state: Dict[str, Any] = {
            "encoder": self.name,
            "format_version": STATE_FORMAT_VERSION,
            "config": self.config(),
        }
        if hasattr(self, "n_samples_"):
            state["n_samples"] = int(self.n_samples_)
            state["n_features"] = int(self.n_features_)
        return state

    @classmethod
    def from_state_dict(cls, state: Dict[str, Any], **overrides: Any) -> "Encoder":
        """A new encoder built from ``state["config"]`` (updated by ``overrides``, e.g.
        ``device="cuda"``) with the fitted state loaded."""
        cfg = dict(state.get("config", {}))
        cfg.update(overrides)
        return cls(**cfg).load_state_dict(state)

    def _check_state(self, state: Dict[str, Any]) -> None:
        if state.get("encoder") != self.name:
            raise ValueError(f"state is for encoder {state.get('encoder')!r}, not {self.name!r}")
        version = state.get("format_version")
        if version != STATE_FORMAT_VERSION:
            raise ValueError(f"state format version {version!r}; this haul reads {STATE_FORMAT_VERSION}")

    def _check_parts(self, parts: Sequence[str]) -> None:
        parts = tuple(parts)
        unknown = [p for p in parts if p not in self.parts]
        if unknown or not parts or len(set(parts)) != len(parts):
            raise ValueError(
                f"encoder {self.name!r}: representation parts must be distinct names from "
                f"{list(self.parts)}, got {list(parts)}"
            )

    def __repr__(self) -> str:
        cfg = ", ".join(f"{k}={v!r}" for k, v in self.config().items())
        return f"{type(self).__name__}({cfg})"
