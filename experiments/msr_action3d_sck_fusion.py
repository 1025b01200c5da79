"""MSR Action3D: does a kernel SVM on a sequence compatibility kernel (SCK) add anything to
``classifier=fv_nbnn``?  Leave-one-subject-out on the training subjects 1, 3, 5, 7, 9 only
(``--test``: the test subjects, for a row already chosen).

NBNN matches every test frame to the single nearest training frame of each class.  A sequence
compatibility kernel (Koniusz, Cherian & Porikli, ECCV 2016) compares two whole sequences instead:
the mean, over all pairs of their frames, of a Gaussian kernel on the frame descriptors and on
their normalised times, ``K(X, Y) = mean_ij exp(-|x_i - y_j|² / (g V))``, cosine-normalised
(``K(X, Y) / sqrt(K(X, X) K(Y, Y))``), where ``V`` is the descriptors' total variance.  It is a
kernel, so an SVM learns which frames matter, which NBNN cannot.

* Frame descriptor: that of the packaged ``fv_nbnn`` (:class:`haul.classifiers.nbnn.FrameBank`:
  the Fisher encoder's frame points with their differences to the frames -6, -3, 3, 6 away,
  standardised and projected on 64 principal axes fitted on the fold's training frames, plus the
  normalised time times ``time_scale``).
* Classifier: one-vs-rest hinge SVMs on the precomputed kernel (C = ``C``).
* Fusion: the packaged fv_nbnn score (LinearSVC on the Fisher vectors minus 0.3 times the NBNN
  distances, both as in ``msr_action3d_nbnn_fusion.py --lsvc``) plus ``gamma`` times the SCK
  SVM's scores standardised per sequence.

Measured 2026-12-23 (stop 24; pooled LOSO accuracy over the 291 training instances; columns
``gamma`` 0 / 0.1 / 0.2 / 0.3 / 0.5 / 1.0 / the SCK SVM alone; gamma 0 is the packaged fv_nbnn):

    {"g": 0.05}                      94.2 / 92.1 / 90.0 / 89.0 / 86.9 / 77.3 / 53.6
    {"g": 0.1}                       94.2 / 92.4 / 91.1 / 90.7 / 89.3 / 84.9 / 70.4
    {"g": 0.25}                      94.2 / 92.8 / 92.8 / 92.4 / 91.8 / 89.0 / 81.8
    {"g": 0.5}                       94.2 / 92.8 / 93.5 / 93.1 / 92.1 / 90.4 / 85.9
    {"g": 1}                         94.2 / 93.1 / 93.1 / 91.8 / 91.4 / 89.0 / 86.6
    {"g": 2}                         94.2 / 93.8 / 94.2 / 93.5 / 92.1 / 90.4 / 81.4
    {"g": 4}                         94.2 / 93.8 / 94.2 / 94.2 / 92.4 / 89.7 / 77.7
    {"g": 1, "C": 100} / {"g": 2, "C": 100}   best 93.5 / 93.1 fused; alone 85.9 / 86.9

The SCK SVM alone reaches 86.6 %, about NBNN alone (85.2 %), but fused with fv_nbnn no weight is
above it.  Not adopted; the test subjects were not read.

Usage::

    /work/bin/hpy experiments/msr_action3d_sck_fusion.py '{"g": 0.1}' '{"g": 0.25, "C": 100}'
"""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import numpy as np  # noqa: E402
import torch  # noqa: E402

import msr_action3d_nbnn_fusion as F  # noqa: E402
from haul.classifiers.nbnn import FrameBank, context_descriptors  # noqa: E402

F.LSVC = True  # the app's classifier=linear_svm on the Fisher vectors, as the packaged fv_nbnn
E = F.E
DEFAULTS = dict(g=0.1, C=10.0, time_scale=10.0, context=[-6, -3, 3, 6], pca=64)


def descriptors(o: dict, tr: np.ndarray, idx: np.ndarray):
    """Projected frame descriptors (with the time column) of the records ``idx`` (which hold
    ``tr``), the projection fitted on the frames of the records ``tr``; and the training
    descriptors' total variance."""
    fb = FrameBank(context=o["context"], pca=o["pca"], time_scale=o["time_scale"], centers=None)
    raw = {i: context_descriptors(F.frame_source(int(i), "points").astype(np.float64), fb.context) for i in idx}
    fb._fit_projection(np.concatenate([raw[i] for i in tr]))
    D = {i: fb._describe(r, np.linspace(0, 1, len(r)) if len(r) > 1 else np.zeros(1)) for i, r in raw.items()}
    return D, float(np.concatenate([D[i] for i in tr]).var(0).sum())


def sck_gram(D: dict, idx: np.ndarray, gs, V: float) -> dict:
    """Cosine-normalised SCK Gram matrices (len(idx), len(idx)), one per ``g`` in ``gs``."""
    X = torch.from_numpy(np.concatenate([D[i] for i in idx])).double()
    lens = np.array([len(D[i]) for i in idx])
    seg = torch.from_numpy(np.repeat(np.arange(len(idx)), lens))
    A = torch.zeros(len(X), len(idx), dtype=torch.float64)
    A[torch.arange(len(X)), seg] = torch.from_numpy(1.0 / lens[seg.numpy()])
    sq = (X ** 2).sum(1)
    out = {g: torch.zeros(len(idx), len(idx), dtype=torch.float64) for g in gs}
    step = 2048
    for a in range(0, len(X), step):
        d2 = (sq[a:a + step, None] + sq[None] - 2.0 * X[a:a + step] @ X.T).clamp_min(0.0)
        for g in gs:
            E_ = torch.exp(-d2 / (g * V)) @ A  # (chunk, n): mean over the other sequence's frames
            out[g] += A[a:a + step].T @ E_  # mean over this sequence's frames
    res = {}
    for g, K in out.items():
        d = torch.sqrt(torch.diagonal(K))
        res[g] = (K / d[:, None] / d[None]).numpy()
    return res


def sck_scores(rows):
    """The third model of :func:`msr_action3d_nbnn_fusion.third_score_loso`: the SCK SVMs' scores
    of every row (a dict of changes from DEFAULTS), one Gram matrix per kernel width and
    descriptor setting."""
    rows = [{**DEFAULTS, **r} for r in rows]

    def third(tr, te, cls):
        idx, grams, out = np.concatenate([tr, te]), {}, []
        for o in rows:
            key = (o["time_scale"], tuple(o["context"]), o["pca"])
            if key not in grams:
                D, V = descriptors(o, tr, idx)
                grams[key] = sck_gram(D, idx, sorted({r["g"] for r in rows if
                                                     (r["time_scale"], tuple(r["context"]), r["pca"]) == key}), V)
            K = grams[key][o["g"]]
            out.append(F.kernel_svm_scores(K, tr, cls, float(o["C"])))
        return out
    return third


if __name__ == "__main__":
    torch.set_num_threads(1)
    F.third_main(sck_scores, sys.argv[1:])
