"""Pictures of results (PNG), drawn with matplotlib's Agg backend."""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np


def confusion_png(M: np.ndarray, classes: Sequence[str], path: Path, title: str = "") -> Path:
    """Row-normalised confusion matrix (rows = truth) with counts in the cells.

    Parameters
    ----------
    M : ndarray of int, shape (C, C)
    classes : sequence of str, length C
    path : Path
        PNG to write.
    """
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    M = np.asarray(M)
    C = len(classes)
    rates = M / np.maximum(M.sum(1, keepdims=True), 1)
    size = max(4.0, 0.45 * C + 2.5)
    fig, ax = plt.subplots(figsize=(size + 1.0, size))
    im = ax.imshow(rates, cmap="viridis", vmin=0.0, vmax=1.0)
    ax.set_xticks(range(C), labels=classes, rotation=60, ha="right", fontsize=8)
    ax.set_yticks(range(C), labels=classes, fontsize=8)
    ax.set_xlabel("predicted")
    ax.set_ylabel("truth")
    for i in range(C):
        for j in range(C):
            if M[i, j]:
                ax.text(j, i, str(M[i, j]), ha="center", va="center", fontsize=7,
                        color="black" if rates[i, j] > 0.5 else "white")
    if title:
        ax.set_title(title, fontsize=10)
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04, label="fraction of the true class")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
