"""MSR Action3D: do whole-sequence descriptors of other kinds add anything to
``classifier=fv_nbnn``?  Leave-one-subject-out on the training subjects 1, 3, 5, 7, 9 only
(``--test``: the test subjects, for a row already chosen).

The Fisher vectors and the NBNN frame bank describe the frames one by one.  A kernel-matrix
representation (Ker-RP, Wang, Wang & Zhou, ICCV 2015) describes how the coordinates move
together: in every cell of a temporal pyramid, each of the ``d`` coordinate trajectories
``f_i`` (the cell's values of one coordinate of the normalised shared skeleton, standardised on
the training frames) is compared with every other, ``M_ij = exp(-|f_i - f_j|² / (g · 2 n))``
over the cell's ``n`` frames (``kernel`` ``rbf``), or ``M`` is their covariance (``cov``: the
log-Euclidean Cov3DJ).  ``M + eps I`` is mapped by the matrix logarithm and its upper triangle
(off-diagonal terms times sqrt 2) is the cell's descriptor.  The cells' descriptors, standardised
on the training records and L2-normalised, feed one-vs-rest hinge SVMs on the linear kernel
(C = ``C``).

``kernel`` ``darwin`` is rank pooling instead (VideoDarwin, Fernando et al., CVPR 2015): the frame
points of the packaged ``fv_nbnn`` (:func:`msr_action3d_nbnn_fusion.frame_source`), standardised
on the training frames, as running means, signed square roots, and the weights of a ridge
regression (``lam``) of the normalised time on them, forwards and backwards: how the sequence
evolves, which a pyramid of pooled cells sees only coarsely.

``kernel`` ``fv`` is a part of the body's own SVM instead: the packaged Fisher vectors' blocks of
the features of ``part`` only (:data:`PARTS`, by index among the 30 ``combined_arms`` features),
every cell L2-normalised again, the app's ``classifier=linear_svm`` (C = ``C``) on them, as an
actionlet-like expert for the arm actions that are confused.

* ``vel``: the coordinates' velocities times ``vel`` as more trajectories (0: none);
* ``levels``: the pyramid (default 1, 2, 3); ``eps``: the regulariser of the logarithm.
* Fusion: the packaged fv_nbnn score plus ``gamma`` times the SVMs' standardised scores
  (:func:`msr_action3d_nbnn_fusion.third_score_loso`).

Measured 2026-12-24 (stop 25; pooled LOSO accuracy over the 291 training instances; columns
``gamma`` 0 / 0.1 / 0.2 / 0.3 / 0.5 / 1.0 / the descriptor's SVM alone; gamma 0 is the packaged
fv_nbnn; ``--small``: gamma 0 / 0.01 / 0.02 / 0.03 / 0.05 / 0.07):

    {}  (Ker-RP, g 1)                       94.2 / 92.8 / 92.1 / 91.1 / 89.7 / 84.2 / 70.8
    {"g": 0.25} / {"g": 4}                  best fused 92.4 / 92.8; alone 61.2 / 73.9
    {"vel": 5, "g": 2}                      94.2 / 93.1 / 93.1 / 92.8 / 91.1 / 89.0 / 82.1
    {"vel": 10, "g": 2}                     the same (the trajectories are standardised)
    {"vel": 5, "g": 8}                      94.2 / 92.1 / 92.1 / 91.8 / 90.4 / 89.3 / 84.2
    {"vel": 5, "g": 2, "levels": [1, 2, 4]} 94.2 / 93.1 / 93.5 / 91.8 / 90.7 / 88.7 / 80.1
    {"kernel": "cov"} / + "vel": 5          best fused 92.8 / 93.1; alone 75.3 / 83.2
    {"kernel": "darwin"} / + "lam": 10      best fused 92.4 / 92.8; alone 57.4 / 62.2
    --small {"vel": 5, "g": 2}              94.2 / 94.2 / 93.8 / 93.5 / 93.5 / 93.1
    --small {"kernel": "darwin"}            94.2 / 94.2 / 93.8 / 93.8 / 93.8 / 92.8

    {"kernel": "fv", "part": "arms" / "upper" / "right" / "right_trunk"}
                                            best fused 92.8 each (gamma 0.1); alone 88.3 / 90.0 /
                                            85.9 / 88.0; with --small 94.2 at 0.01, then
                                            93.8 / 94.2 / 93.8 / 93.8 at 0.02

How the coordinates move together (Ker-RP, log-Euclidean covariance) and how the frames evolve
(rank pooling) are weaker alone than NBNN alone (85.2 %).  With fv_nbnn no weight is above it, and
every weight above 0.02 loses.  The same holds for an SVM on the arms' Fisher vectors only, which
alone is near the whole body's (90.0 % for the upper body against 90.7 %).  Not adopted; the test subjects were not read.

Usage::

    /work/bin/hpy experiments/msr_action3d_descriptor_fusion.py '{}' '{"kernel": "cov"}' '{"kernel": "darwin"}'
"""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import numpy as np  # noqa: E402

import msr_action3d_nbnn_fusion as F  # noqa: E402

F.LSVC = True  # the app's classifier=linear_svm on the Fisher vectors, as the packaged fv_nbnn
E = F.E
_RIGHT, _LEFT, _TRUNK = [4, 5, 13, 14, 19, 22, 23, 25, 27], [2, 3, 11, 12, 19, 20, 21, 24, 26], [0, 1, 10, 28, 29]
#: feature indices (of the 30 ``combined_arms`` features: ξ 0-9, joint vectors 10-19, velocities
#: 20-23, the extra arm vectors 24-29) of the parts of the body for ``kernel`` ``fv``
PARTS = {"arms": sorted(set(_RIGHT + _LEFT)), "upper": sorted(set(_RIGHT + _LEFT + _TRUNK)),
         "right": _RIGHT, "right_trunk": sorted(set(_RIGHT + _TRUNK))}
DEFAULTS = dict(kernel="rbf", g=1.0, vel=0.0, levels=[1, 2, 3], eps=1e-3, C=10.0, lam=1.0, part="arms")


def trajectories(i: int, o: dict) -> np.ndarray:
    """The coordinate trajectories of record ``i``, shape (T, d): the normalised shared
    skeleton's 48 coordinates, plus their velocities times ``vel``."""
    x = E.POS[i].reshape(len(E.POS[i]), -1).astype(np.float64)
    return np.concatenate([x, E.deriv(x) * o["vel"]], 1) if o["vel"] else x


def logm_triu(M: np.ndarray) -> np.ndarray:
    """Upper triangle of the matrix logarithm of the SPD matrix ``M`` (d, d), shape (d (d + 1) / 2,),
    the off-diagonal terms times sqrt 2 (so that the Euclidean norm is the Frobenius norm)."""
    w, U = np.linalg.eigh(M)
    L = (U * np.log(np.maximum(w, 1e-12))) @ U.T
    iu = np.triu_indices(len(M))
    return L[iu] * np.where(iu[0] == iu[1], 1.0, np.sqrt(2.0))


def descriptor(x: np.ndarray, o: dict) -> np.ndarray:
    """Kernel-matrix descriptor of trajectories ``x`` (T, d), already standardised: the cells of
    the pyramid ``levels``, concatenated."""
    T, d = x.shape
    t = np.linspace(0, 1, T) if T > 1 else np.zeros(1)
    out = []
    for lv in o["levels"]:
        c = np.minimum((t * lv).astype(int), lv - 1)
        for k in range(lv):
            seg = x[c == k] if (c == k).sum() >= 2 else x
            n = len(seg)
            if o["kernel"] == "rbf":
                sq = (seg ** 2).sum(0)
                D2 = np.maximum(sq[:, None] + sq[None] - 2.0 * seg.T @ seg, 0.0) / n
                M = np.exp(-D2 / (2.0 * o["g"]))
            else:
                z = seg - seg.mean(0)
                M = z.T @ z / n
            out.append(logm_triu(M + o["eps"] * np.eye(d)))
    return np.concatenate(out)


def darwin(z: np.ndarray, lam: float) -> np.ndarray:
    """Rank-pooling weights (F,) of standardised frame values ``z`` (T, F): ridge regression
    (``lam``) of ``t / T`` on the signed square roots of the running means, with a bias."""
    T = len(z)
    t = np.arange(1, T + 1, dtype=np.float64)
    v = np.cumsum(z, 0) / t[:, None]
    v = np.concatenate([np.sign(v) * np.sqrt(np.abs(v)), np.ones((T, 1))], 1)
    return np.linalg.solve(v.T @ v + lam * np.eye(v.shape[1]), v.T @ (t / T))[:-1]


def records_descriptors(o: dict, tr: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """The descriptors (len(idx), D) of row ``o`` of the records ``idx``, the standardisation of
    their values fitted on the records ``tr``."""
    darw = o["kernel"] == "darwin"
    X = {i: F.frame_source(int(i), "points").astype(np.float64) if darw else trajectories(int(i), o) for i in idx}
    Xtr = np.concatenate([X[i] for i in tr])
    mu, sd = Xtr.mean(0), Xtr.std(0) + 1e-6
    if darw:
        return np.stack([np.concatenate([darwin(z, o["lam"]), darwin(z[::-1], o["lam"])])
                         for z in ((X[i] - mu) / sd for i in idx)])
    return np.stack([descriptor((X[i] - mu) / sd, o) for i in idx])


def part_scores(o: dict, tr: np.ndarray, te: np.ndarray, cls: np.ndarray) -> np.ndarray:
    """Scores (len(te), classes) of the app's linear SVM on the packaged Fisher vectors' blocks of
    the features ``PARTS[o["part"]]``, every pyramid cell L2-normalised again."""
    from haul.classifiers.linear import LinearSVMClassifier
    R, a, b = F.fisher_vectors(tr, te)
    n, C = len(R), sum(F.BASE.get("pyr", (1, 2, 3)))  # the pyramid's cells
    X = R.reshape(n, C, 30, -1)[:, :, PARTS[o["part"]]].reshape(n, C, -1)
    X = (X / np.linalg.norm(X, axis=-1, keepdims=True).clip(1e-12)).reshape(n, -1) / np.sqrt(C)
    m = LinearSVMClassifier(C=float(o["C"])).fit(X[a], E.L[tr].astype(str))
    assert list(m.classes_) == list(cls)
    return m.decision_function(X[b])


def descriptor_scores(rows):
    """The third model of :func:`msr_action3d_nbnn_fusion.third_score_loso`: the SVMs' scores of
    every row (a dict of changes from DEFAULTS)."""
    rows = [{**DEFAULTS, **r} for r in rows]

    def third(tr, te, cls):
        idx, out = np.concatenate([tr, te]), []
        for o in rows:
            if o["kernel"] == "fv":
                out.append(part_scores(o, tr, te, cls))
                continue
            R = records_descriptors(o, tr, idx)
            m, s = R[:len(tr)].mean(0), R[:len(tr)].std(0) + 1e-6
            R = (R - m) / s
            R /= np.linalg.norm(R, axis=1, keepdims=True)
            K = R @ R.T
            out.append(F.kernel_svm_scores(K, tr, cls, float(o["C"])))
        return out
    return third


if __name__ == "__main__":
    F.third_main(descriptor_scores, sys.argv[1:])
