"""MSR Action3D: the Fisher-vector SVM fused with a naive-Bayes nearest-neighbour (NBNN) frame
classifier, chosen by leave-one-subject-out on the training subjects 1, 3, 5, 7, 9 only
(``--test`` reports the chosen row on the test subjects 2, 4, 6, 8, 10, once).

The Fisher vectors pool every frame into the cells of a temporal pyramid; what a frame looked like
next to its neighbours is lost inside a cell.  NBNN (Boiman, Shechtman & Irani, CVPR 2008) keeps
it: every frame of a test sequence is a descriptor, and the distance of the sequence to a class is
the mean, over its frames, of the squared distance to the nearest frame of that class's training
sequences (image-to-class, here sequence-to-class).

* Frame descriptor: the Fisher encoder's points of the frame (``ξ``, velocity and acceleration of
  the 30 ``combined_arms`` features, the base row of ``msr_action3d_fisher_explore.py``), plus
  their differences to the frames ``ctx`` away, standardised on the training frames, projected on
  their first ``pca`` principal axes, plus the frame's normalised time times ``lam``.
* Fusion: the SVM's one-vs-rest scores minus ``beta`` times the class distances standardised over
  the classes of that sequence.  ``beta = 0`` is the Fisher-vector SVM alone; a large ``beta`` is
  NBNN alone.
* The SVM is the one-vs-rest hinge SVM on the precomputed linear kernel of
  ``msr_action3d_fisher_explore.py`` (C = 10), the stand-in of every LOSO row there.

Measured 2026-12-23 (pooled LOSO accuracy over the 291 training instances; one row per setting,
columns ``beta``; ``centers``: every class's frames condensed to that many k-means centres), with
the script's first, own NBNN code (float64, the projection by SVD).  Every row now runs through
the app's :class:`haul.classifiers.nbnn.FrameBank` (:data:`ROWS`, ``lam`` its ``time_scale``), which
has no ``sub``: that row is not in :data:`ROWS`.  Rerun through it (``9``), the last four rows
give the same figures, but for NBNN alone with 128 centres (85.2 % against 85.6 %).

    lam  ctx           pca  sub  centers |  0.1   0.2   0.3   0.5   1.0  NBNN alone  (beta 0: 91.4)
    10   -             -    1    -       | 91.8  90.7  90.7  90.0  89.7  82.8
    30   -             -    1    -       | 91.8  91.4  90.4  89.3  88.3  82.8
    10   -3, 3         -    1    -       | 91.8  92.1  91.8  91.8  89.7  82.1
    10   -6, -3, 3, 6  -    1    -       | 91.8  92.4  92.8  91.8  89.7  81.8
    30   -3, 3         -    1    -       | 91.8  92.1  92.1  91.1  89.7  82.5
    10   -2, 2         -    1    -       | 91.8  92.4  91.8  91.4  88.7  81.1
    3    -3, 3         -    1    -       | 91.4  91.8  92.1  92.1  90.0  81.4
    10   -6, -3, 3, 6  64   1    -       | 92.1  92.1  93.1  93.1  92.4  85.2   first choice
    10   -6, -3, 3, 6  32   1    -       | 92.1  92.1  92.1  93.1  92.4  83.2
    10   -6, -3, 3, 6  -    2    -       | 91.8  92.1  92.4  91.8  89.7  81.4   (every 2nd frame)
    10   -6, -3, 3, 6  64   1    256     | 92.1  92.1  93.1  93.8  93.1  86.3   chosen
    10   -6, -3, 3, 6  64   1    128     | 92.1  92.4  93.1  93.5  92.1  85.6
    10   -6, -3, 3, 6  64   1    64      | 92.1  92.4  92.4  92.4  91.1  84.5
    10   -6, -3, 3, 6  32   1    256     | 92.1  92.1  92.4  93.1  92.8  84.2

Every fused row with a context of frames is above the base at beta 0.2 and 0.3, by 1 to 5
instances of 291; the chosen row is 7 above it at beta 0.5.  The first choice (pca 64, beta 0.5, all training frames) was run on the test
subjects once: **89.82 %** (247 of 275) against **88.36 %** (243) for the same SVM alone.  The
k-means centres were then tried to cut the test-time cost; the chosen row (256 centres per class,
beta 0.5: LOSO 93.8 %), run on the test subjects once: **89.82 %** (247) again, with the NBNN
stage at 0.86 ms per test sequence (median, one thread, projection included).  The app's
``classifier=linear_svm`` alone gives 88.73 % (244) there.  The fusion is not in the app yet.
The test subjects were read for these two runs only.

Usage::

    /work/bin/hpy experiments/msr_action3d_nbnn_fusion.py            # the LOSO rows above
    /work/bin/hpy experiments/msr_action3d_nbnn_fusion.py --test     # the chosen row, test subjects
    /work/bin/hpy experiments/msr_action3d_nbnn_fusion.py --lsvc 7   # rows 7.. (of ROWS) with the app's LinearSVC

``--lsvc`` uses the app's ``classifier=linear_svm`` (LinearSVC, C = 10) on the Fisher vectors in
place of the kernel stand-in.  Measured 2026-12-23 on the chosen row (pca 64, 256 centres), LOSO,
columns beta 0 / 0.1 / 0.2 / 0.3 / 0.5 / 1.0 / NBNN alone: 90.7 / 91.8 / 92.4 / 93.5 / **94.2** /
93.1 / 86.3 (150 s).  On the test subjects (a third read, the same row and beta 0.5):
**89.45 %** (246) against **89.09 %** (245) for LinearSVC alone.  So with the app's classifier
the fusion gains 10 instances of 291 in LOSO and 1 of 275 on the test subjects.

Measured 2026-12-23 (later), ``--lsvc 10`` (rows 10.. of :data:`ROWS`), to cut the test-time cost
(columns as above):

    centers 128: 90.7 / 92.4 / 92.1 / **94.2** / 93.8 / 92.1 / 85.6   (184 s)
    centers 64:  90.7 / 92.1 / 92.4 / 92.8 / 92.1 / 90.7 / 84.5        (138 s)

128 centres reach the same best LOSO (94.2 %, at beta 0.3) as 256 (at beta 0.5) with half the
products, 64 fewer: so the app's ``classifier=fv_nbnn`` (:mod:`haul.classifiers.nbnn`) is pca 64,
128 centres, beta 0.3.  Through the app, LOSO on the training subjects
(``dataset.protocol=loso 'dataset.test_subjects=[]'``) gives 94.16 % (256 centres, beta 0.5)
against 91.07 % for ``classifier=linear_svm``; the closing note of issue 12 has the rest.

``--bank JSON ...`` runs rows of the app's own :class:`haul.classifiers.nbnn.FrameBank` (options
``context``, ``pca``, ``time_scale``, ``centers``; ``src``: ``points``, ``pose`` (normalised joint
positions, velocities, accelerations: Moving Pose, Zanfir et al. 2013) or ``both``; ``agg``: the
aggregation of the frames' distances (:func:`aggregate`); ``banks``: a
list of option sets whose standardised distances are summed; ``metric``, ``wmotion``,
``by_subject``, ``speeds``, ``mirror``, ``etime``: below; ``feats``: only those features'
points, by index among the 30), with the fold's SVM scores cached in /tmp (``--svm JSON``: the
SVM's row, as changes from ``BASE`` in the keys of ``msr_action3d_fisher_explore.py``).  Measured 2026-12-23 with ``--lsvc``, from the packaged options ({}: pca 64, 128 centres,
context -6, -3, 3, 6, time 10), columns beta 0 / 0.1 / 0.2 / 0.3 / 0.5 / 1.0 / NBNN alone:

    {}                                       90.7 / 92.4 / 92.1 / 94.2 / 93.8 / 92.1 / 85.2
    context -10, -6, -3, 3, 6, 10            90.7 / 92.1 / 92.8 / 93.5 / 93.5 / 92.8 / 85.6
    context -6, -3, -1, 1, 3, 6              90.7 / 92.1 / 93.1 / 93.8 / 93.5 / 91.1 / 83.5
    context -8, -4, 4, 8 / -12, -6, 6, 12    92.8 / 92.1 at beta 0.3 (best 93.1 / 92.8)
    pca 96 / 48                              93.5 / 93.5 at beta 0.3 (best 93.5 / 93.8)
    time_scale 5 / 20                        94.5 / 93.1 at beta 0.3 (best 94.5 / 93.8)
    centers 192                              93.8 at beta 0.3, 94.2 at 0.5
    src pose / both                          91.1 / 92.8 at best (NBNN alone 78.4 / 84.5)
    banks [{}, pose] / [{}, context -2, 2]   92.8 / 93.8 at best
    agg sqrt / median / trim:0.1 / trim:0.2 / rank    93.1 / 93.5 / 93.5 / 92.8 / 91.8 at best
        (``agg``: how the frames' squared distances make a class distance, :func:`aggregate`)

    (a plateau: nothing above the packaged row by more than one instance, so it stays as it is)

Measured 2026-12-23 (a later stop), the same columns; none adopted:

    agg local:1 / local:3 / local:6 / local:10     93.1 / 93.1 / 93.8 / 94.2 at best
        (local NBNN, McCann & Lowe 2012: each frame's distances minus its (k+1)-th nearest class's,
        only the negative parts kept)
    banks of body parts (``feats``: left arm, right arm, legs, torso) / the same plus {} /
    {} plus the right arm / the arms and legs           92.1 / 92.8 / 93.5 / 91.8 at best
        (parts matched apart, so that a new subject's frame can combine parts of several
        training frames: all below the whole frame)
    --svm '{"crops": [[0.1, 1], [0, 0.9]]}' with {}     91.8 / 92.4 / 93.8 / 94.2 / 93.8 / 92.1
        (the SVM trained with two cropped copies of every sequence: one more instance alone,
        none fused)

Measured 2026-12-23 (stop 23), the same columns; none adopted:

    metric 1.0 (the packaged row, through the new code) 90.7 / 92.4 / 92.1 / 94.2 / 93.8 / 92.1 / 85.2
    metric 0.5 / 0.2 / 0.0                          93.5 / 94.2 / 93.8 at best (NBNN alone 83.2 / 82.1 / 82.1)
        (``metric`` = a: the projected descriptors whitened by the frames' within-class
        covariance shrunk to a, :func:`_metric_bank`)
    wmotion 0.25 / 0.5 / 1.0 / -0.25                94.2 / 93.8 / 93.1 / 93.8 at best
        (``wmotion`` = g: each frame's distances weighted by its joint speed to the power g,
        :func:`motion_weights`, so that idle frames count less, or more for g < 0)
    --svm '{"nap": 120}' / '{"nap": 50}' with {}    92.1 / 92.8 / 92.8 / 93.5 / 92.4 / 90.0
                                                    91.4 / 91.8 / 92.8 / 93.1 / 93.1 / 90.0
        (the Fisher vectors' leading within-class axes projected out before the SVM, the
        ``nap`` rows of ``msr_action3d_fisher_explore.py``: more alone, less fused)
    --svm '{"etime": 1}' with {}                    91.4 / 93.5 / 94.2 / 93.8 / 93.8 / 92.4
    --svm with root->wrist l, r once more in extra  91.8 / 92.1 / 92.4 / 93.8 / 94.2 / 91.8
        (the two SVM rows one instance above the base alone in msr_action3d_fisher_explore.py:
        fused, not above the packaged row)
    by_subject, centers 128 / 256 / 512 in all      92.1 / 92.8 / 93.1 at best (NBNN alone 81.1 / 80.1 / 81.4)
        (``by_subject``: a bank per class and training subject, the class's distance that of its
        nearest subject: one subject's style kept whole loses to frames pooled over subjects)
    banks [{}, time_scale 5, time_scale 20] / [{}, centers 256, centers 192] /
    [{}, context -8, -4, 4, 8, context -10, -6, -3, 3, 6, 10] / [{}, pca 48, pca 96]
                                                    94.2 / 94.2 / 93.8 / 94.2 at best (beta 0.1-0.2:
                                                    three banks' distances summed)
        (the packaged bank averaged with its LOSO neighbours, to smooth the choice: the same)
    --svm '[{}, {"K": 20}, {"vel": 4}, {"vel": 6}]' with {}   91.4 / 92.1 / 92.4 / 93.1 / 93.8 / 92.1
    the same SVMs with banks [{}, centers 256, time_scale 30, context -4, -2, 2, 4]
                                                    91.4 / 93.8 / 93.1 / 91.4 / 90.0 / 88.3 (stop 25)
        (``--svm`` a list: an ensemble, the SVM rows' scores averaged; the packaged SVM averaged
        with its LOSO neighbours, alone or with a bank ensemble: one instance above the SVM alone,
        fused not above the packaged row)
    --svm '{"C": 3}' / '{"C": 30}' with {}         94.2 / 93.8 at best (beta 0.5 / 0.3; stop 25)
    --svm '{"crops": [[0.1, 1], [0, 0.9]], "tta_crops": 0.5}' / "tta_crops": 1 with {}
                                                    91.4 / 92.4 / 93.5 / 93.8 / 93.8 / 92.1 (with 1 the
                                                    same, but beta 0: 91.8)
        (``tta_crops``: the test sequence's two crops scored too and averaged with the whole,
        against the same crops for training only above: no better)
    --pairs 10 1 100 (the pair SVM's C; columns lam 0 / 0.1 / 0.2 / 0.3 / 0.5 / 1 / 2 / 100)
        C = 10 / 100:  94.2 / 93.8 / 93.5 / 93.5 / 92.4 / 92.1 / 90.7 / 88.3
        C = 1:         94.2 / 93.8 / 93.5 / 93.1 / 92.8 / 91.1 / 89.7 / 78.7
        (:func:`pair_refine_loso`: the fused two best classes decided again by a one-vs-one SVM
        on their Fisher vectors; every weight on it loses)
    mirror, centers 128 / 256                       94.2 / 94.2 at best (NBNN alone 82.1 / 82.8)
        (``mirror``: the training records' left-right mirrored copies in the bank as well)
    etime 1 / 0.5 / 1 with time_scale 20            94.2 / 94.2 / 93.5 at best (NBNN alone 85.9 / 85.9 / 85.6)
    --svm '{"etime": 1}' with etime 1 / 0.5         94.2 / 94.2 at best
        (``etime``: the frames' time on the axis of cumulative motion, as the ``etime`` of
        ``msr_action3d_fisher_explore.py``, for the bank: no better matched than by the clock)
    speeds [0.8, 1.25] / [0.7, 0.85, 1.2, 1.4] / [0.9, 1.1]     93.8 / 93.1 / 93.8 at best (NBNN alone 84.9 / 88.0 / 84.5)
    speeds [0.8, 1.25], centers 256 / four speeds, centers 256 / 384   93.1 / 92.8 / 92.8 (alone 88.0 / 86.6 / 86.9)
        (``speeds``: the bank also holds the training sequences played faster or slower,
        :func:`played_at`: NBNN alone gains up to 8 instances, the fusion loses 1 to 4)
    DTW class distances fused as a third score      94.2 at weight 0, 93.8 and less above it
        (the frame points standardised and projected on 32 principal axes, DTW in a 30 % band
        divided by the sum of the two lengths, the nearest training sequence of each class;
        DTW 1-NN alone 69.8 %; a one-off script, not kept)

Measured 2026-12-23 (stop 24), the same columns; none adopted:

    agg margin:0.5 / margin:1 / margin:2            93.5 / 92.8 / 92.1 at best (NBNN alone 84.2 / 82.8 / 80.4)
        (each frame's distances weighted by its margin, the second-nearest class's distance minus
        the nearest's, to that power: frames that tell classes apart count more, as the key frames
        of Moving Pose, Zanfir et al. 2013)
    the SVM's scores standardised per sequence too, beta 0.1 / 0.2 / 0.3 / 0.5 / 0.7 / 1.0 / 1.5 / 2.0
                                                    91.4 / 92.1 / 92.4 / 92.1 / 92.8 / 93.1 / 93.8 / 93.1
        (both scores on one scale before the sum; a one-off script, not kept)
    each class's k nearest descriptors averaged: 128 centres k 3 / 256 centres k 3 / every frame k 5 / k 15
                                                    93.1 / 93.5 / 93.5 / 92.4 at best (NBNN alone 80.8 / 85.2 / 84.2 / 81.1;
                                                    k 1 reproduces the packaged row; a one-off script, not kept)

``msr_action3d_sck_fusion.py`` adds a kernel SVM on a sequence compatibility kernel (all pairs of
frames compared, not only the nearest) as a third score: it does not help either.

Since stop 22 ``--lsvc`` runs the app's own ``classifier=linear_svm`` (the same problem as
LinearSVC, solved on the Gram matrix, :mod:`haul.classifiers.linear`) rather than sklearn's
LinearSVC: the folds' scores differ by at most 5e-5 and label alike, and the row {} gives the
figures above but for beta 1.0 (91.8 against 92.1 %, one instance).  The crop row was run before.

``msr_action3d_tcn_fusion.py`` fuses a third model, a small temporal convolutional network on the
same frame points; ``msr_action3d_sck_fusion.py`` a sequence compatibility kernel SVM; and
``msr_action3d_descriptor_fusion.py`` kernel-matrix (Ker-RP, log-covariance) and rank-pooling
descriptors.  None helps.

Usage of these rows::

    /work/bin/hpy experiments/msr_action3d_nbnn_fusion.py --lsvc --bank '{}' '{"time_scale": 5}'
    /work/bin/hpy experiments/msr_action3d_nbnn_fusion.py --lsvc --svm '[{}, {"K": 20}]' --bank '{}'
    /work/bin/hpy experiments/msr_action3d_nbnn_fusion.py --lsvc --pairs 10 1 100
"""
import functools
import hashlib
import json
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import numpy as np  # noqa: E402

import msr_action3d_fisher_explore as E  # noqa: E402  (loads and caches MSR Action3D)

M = E.M
#: the base row of msr_action3d_fisher_explore.py (the packaged encoder=fisher, features=combined_arms)
BASE = {"acc": 10, "drop": ["dir"], "vel": 5, "power": 1,
        "extra": [["neck", "wrist_l"], ["neck", "wrist_r"], ["head", "wrist_l"], ["head", "wrist_r"],
                  ["root", "shoulder_l"], ["root", "shoulder_r"]]}
TRAIN = np.flatnonzero(np.isin(E.S, M.TRAIN))
TEST = np.flatnonzero(np.isin(E.S, M.TEST))
BETAS = (0.0, 0.1, 0.2, 0.3, 0.5, 1.0, 1e6)
ROWS = [  # the first table's rows as FrameBank options (time_scale = lam; the sub 2 row is not one)
    {"time_scale": 10, "context": [], "pca": None, "centers": None},
    {"time_scale": 30, "context": [], "pca": None, "centers": None},
    {"time_scale": 10, "context": [-3, 3], "pca": None, "centers": None},
    {"time_scale": 10, "context": [-6, -3, 3, 6], "pca": None, "centers": None},
    {"time_scale": 30, "context": [-3, 3], "pca": None, "centers": None},
    {"time_scale": 10, "context": [-2, 2], "pca": None, "centers": None},
    {"time_scale": 3, "context": [-3, 3], "pca": None, "centers": None},
    {"pca": 64, "centers": None}, {"pca": 32, "centers": None},
    {"pca": 64, "centers": 256}, {"pca": 64, "centers": 128}, {"pca": 64, "centers": 64}, {"pca": 32, "centers": 256},
]
#: the app's classifier=linear_svm on the Fisher vectors (``--lsvc``; another script sets it) rather
#: than the kernel stand-in
LSVC = False
#: the row chosen by LOSO with the kernel stand-in (pca 64, 256 centres, beta 0.5); with --lsvc the
#: app's packaged classifier=fv_nbnn (128 centres, beta 0.3) was chosen instead
CHOSEN, CHOSEN_BETA = {"pca": 64, "centers": 256}, 0.5
#: the packaged fv_nbnn's beta (``classifier.beta``, from the app's structured config)
PACKAGED_BETA = __import__("haul.schema", fromlist=["NBNNFusionConfig"]).NBNNFusionConfig().beta


SVM = {}  #: changes of the SVM's row from BASE (``--svm JSON``: e.g. training crops; ``C``; a list: an ensemble)
#: the weights of a third model's standardised scores in :func:`third_score_loso` (1e6: it alone)
GAMMAS = (0.0, 0.1, 0.2, 0.3, 0.5, 1.0, 1e6)


def svm_scores(tr: np.ndarray, te: np.ndarray):
    """Classes and LinearSVC (C = 10) scores of the records ``te`` from a model trained on ``tr``
    (the row ``BASE`` with the changes ``SVM``; a list of such changes: an ensemble, the rows'
    scores averaged), cached in /tmp by fold and row (the same for every frame-bank row)."""
    rows = SVM if isinstance(SVM, list) else [SVM]
    out = [_svm_row_scores(r, tr, te) for r in rows]
    assert all(list(c) == list(out[0][0]) for c, _ in out)
    return out[0][0], np.mean([sc for _, sc in out], 0)


def _svm_row_scores(row: dict, tr: np.ndarray, te: np.ndarray):
    tag = "" if not row else "_" + hashlib.sha1(json.dumps(row, sort_keys=True).encode()).hexdigest()[:10]
    path = f"/tmp/haul_nbnn_svm_{'lsvc' if LSVC else 'kernel'}{tag}_{len(tr)}_{int(te[0])}_{len(te)}.npz"
    if os.path.exists(path):
        z = np.load(path, allow_pickle=False)
        return z["cls"], z["sc"]
    cls, sc = E.fold_scores({**BASE, **row, "lsvc": LSVC}, tr, te, float(row.get("C", 10.0)))
    np.savez(path, cls=np.asarray(cls).astype(str), sc=sc)
    return np.asarray(cls).astype(str), sc


@functools.lru_cache(maxsize=2 * 600)
def frame_source(i: int, src: str) -> np.ndarray:
    """Per-frame values of record ``i`` for a frame bank, shape (T, M): ``points``, the Fisher
    encoder's points (the app's); ``pose``, the normalised shared-skeleton joint positions with
    their velocities and accelerations (Moving Pose, Zanfir et al. 2013); ``both``, the two."""
    out = []
    if src in ("points", "both"):
        p = E.points(E.feats_of(i, BASE), BASE)
        out.append(p.reshape(len(p), -1))
    if src in ("pose", "both"):
        x = E.POS[i].reshape(len(E.POS[i]), -1)
        v = E.deriv(x)
        out += [x, v, E.deriv(v)]
    return np.concatenate(out, 1).astype(np.float32)


def aggregate(fd: np.ndarray, agg: str) -> np.ndarray:
    """Class distances (C,) from the frames' squared distances (T, C): ``mean`` (the app's),
    ``sqrt`` (mean distance), ``median``, ``trim:F`` (the mean without each class's worst F of
    the frames), ``rank`` (mean over the frames of each class's rank among the classes), ``local:K`` (local NBNN),
    ``margin:P`` (each frame weighted by its margin, second-nearest class minus nearest, to the
    power P)."""
    fd = np.asarray(fd, np.float64)
    if agg == "mean":
        return fd.mean(0)
    if agg == "sqrt":
        return np.sqrt(fd).mean(0)
    if agg == "median":
        return np.median(fd, 0)
    if agg.startswith("trim:"):
        k = max(1, int(round(len(fd) * (1 - float(agg[5:])))))
        return np.sort(fd, 0)[:k].mean(0)
    if agg == "rank":
        return fd.argsort(1).argsort(1).mean(0)
    if agg.startswith("local:"):  # local NBNN (McCann & Lowe 2012): against the (k+1)-th nearest class
        k = int(agg[6:])
        bg = np.sort(fd, 1)[:, k:k + 1]
        return np.minimum(fd - bg, 0.0).mean(0)
    if agg.startswith("margin:"):  # frames weighted by their margin (2nd nearest class - nearest) ** p
        p = float(agg[7:])
        s2 = np.sort(fd, 1)
        w = (s2[:, 1] - s2[:, 0] + 1e-9) ** p
        return (w / w.sum()) @ fd
    raise ValueError(agg)


def loso_folds(test: bool = False):
    """``(training, test)`` record indices of the LOSO folds on the training subjects, or with
    ``test`` the one split training subjects -> test subjects."""
    return [(TRAIN, TEST)] if test else [(TRAIN[E.S[TRAIN] != s], TRAIN[E.S[TRAIN] == s]) for s in M.TRAIN]


def _metric_bank(alpha: float):
    """A :class:`haul.classifiers.nbnn.FrameBank` whose projected descriptors are whitened by the
    frames' within-class covariance, shrunk to ``alpha`` (1: the app's Euclidean metric), at the
    projected descriptors' own total variance."""
    from haul.classifiers.nbnn import FrameBank, context_descriptors

    class MetricBank(FrameBank):
        def fit(self, frames, times, y, classes):
            raw = [context_descriptors(np.asarray(f, np.float64), self.context) for f in frames]
            X = np.concatenate(raw)
            self._fit_projection(X)
            Zp = X @ self.proj_.astype(np.float64) - self.offset_
            yf = np.concatenate([[str(v)] * len(r) for v, r in zip(y, raw)])
            Sw = sum(np.cov(Zp[yf == c].T, bias=True) * (yf == c).sum() for c in np.unique(yf)) / len(Zp)
            P = Sw.shape[0]
            w, U = np.linalg.eigh((1 - alpha) * Sw + alpha * np.trace(Sw) / P * np.eye(P))
            W = U / np.sqrt(w)[None]
            W *= np.sqrt(np.trace(np.cov(Zp.T)) / np.trace(np.cov((Zp @ W).T)))
            self.proj_ = np.ascontiguousarray(self.proj_ @ W, np.float32)
            self.offset_ = np.ascontiguousarray(self.offset_ @ W, np.float32)
            return self._fit_bank(raw, times, y, classes)
    return MetricBank


def bank_distances(o: dict, tr: np.ndarray, te: np.ndarray, cls: np.ndarray) -> np.ndarray:
    """Class distances (len(te), classes ``cls``) of the records ``te`` from the app's
    :class:`haul.classifiers.nbnn.FrameBank` with options ``o`` (``context``, ``pca``,
    ``time_scale``, ``centers``; ``src``, ``feats``, ``agg``) fitted on the records ``tr``."""
    from haul.classifiers.nbnn import FrameBank
    pts = {i: frame_source(i, o.get("src", "points")) for i in np.concatenate([tr, te])}
    if o.get("feats") is not None:  # a part of the body: those features' points only
        pts = {i: p.reshape(len(p), -1, 9)[:, o["feats"]].reshape(len(p), -1) for i, p in pts.items()}
    if o.get("mirror"):  # the training records' left-right mirrored copies in the bank too
        tr = np.concatenate([tr, tr + E.N])
        pts.update({i: frame_source(int(i), o.get("src", "points")) for i in tr})
    tm = {i: E.motion_times(int(i), o) for i in pts}  # uniform, or with ``etime`` on cumulative motion
    if o.get("by_subject"):  # one bank per (class, subject); a class's distance: its nearest subject's
        subj = E.S[tr % E.N].astype(str)
        combos = sorted({(c, s_) for c, s_ in zip(E.L[tr].astype(str), subj)})
        fb = FrameBank(**{k: o[k] for k in ("context", "pca", "time_scale") if k in o},
                       centers=o.get("centers", 128) // max(1, len(set(subj)))).fit(
            [pts[i] for i in tr], [tm[i] for i in tr], [f"{c}|{s_}" for c, s_ in zip(E.L[tr].astype(str), subj)],
            [f"{c}|{s_}" for c, s_ in combos])
        of = [[k for k, (c2, _) in enumerate(combos) if c2 == c] for c in cls]  # each class's banks
        d = np.stack([fb.frame_distances(pts[i], tm[i]).mean(0, dtype=np.float64) for i in te])
        return np.stack([d[:, k].min(1) for k in of], 1)
    Bank = FrameBank if o.get("metric") is None else _metric_bank(float(o["metric"]))
    fr, ft, fy = [pts[i] for i in tr], [tm[i] for i in tr], list(E.L[tr % E.N].astype(str))
    for sp in o.get("speeds", []):  # training copies played sp times faster, for the bank only
        for i in tr:
            q = played_at(pts[i], float(sp))
            fr.append(q); ft.append(np.linspace(0, 1, len(q))); fy.append(str(E.L[i]))
    fb = Bank(**{k: o[k] for k in ("context", "pca", "time_scale", "centers") if k in o}).fit(fr, ft, fy, cls)
    if o.get("wmotion"):  # frames weighted by their joint speed to the power wmotion (idle frames count less)
        return np.stack([motion_weights(i, float(o["wmotion"])) @ fb.frame_distances(pts[i], tm[i]) for i in te])
    return np.stack([aggregate(fb.frame_distances(pts[i], tm[i]), o.get("agg", "mean")) for i in te])


def played_at(p: np.ndarray, speed: float) -> np.ndarray:
    """Frame points (T, 30 * 9) of :func:`frame_source` ``points`` played ``speed`` times faster:
    linearly resampled to ``T / speed`` frames, velocities times ``speed`` and accelerations times
    ``speed²``."""
    from haul.align.dtw import resample
    n = max(int(round(len(p) / speed)), 3)
    q = resample(np.asarray(p, np.float32), n).numpy().reshape(n, -1, 9)
    q[:, :, 3:6] *= speed; q[:, :, 6:9] *= speed ** 2
    return q.reshape(n, -1)


def motion_weights(i: int, gamma: float) -> np.ndarray:
    """Weights (T,) summing to 1: each frame's summed joint speed of the normalised skeleton (central
    differences), over its mean, to the power ``gamma`` (0: the plain mean)."""
    v = np.linalg.norm(E.deriv(E.POS[i].astype(np.float64)), axis=-1).sum(-1)
    w = (v / max(v.mean(), 1e-12) + 1e-3) ** gamma
    return w / w.sum()


def bank_loso(opts: dict, test: bool = False):
    """Correct counts per beta of the app's :class:`haul.classifiers.nbnn.FrameBank` with options
    ``opts`` (:func:`bank_distances`; ``banks``: a list of such option sets whose standardised
    distances are summed), over the LOSO folds (``test``: the test subjects)."""
    from haul.classifiers.nbnn import standardise
    folds = loso_folds(test)
    correct = dict.fromkeys(BETAS, 0)
    for tr, te in folds:
        cls, sc = svm_scores(tr, te)
        z = sum(standardise(bank_distances(o, tr, te, cls)) for o in opts.get("banks", [opts]))
        for beta in BETAS:
            correct[beta] += int((cls[(sc - beta * z).argmax(1)] == E.L[te].astype(str)).sum())
    n = sum(len(te) for _, te in folds)
    return {beta: 100 * c / n for beta, c in correct.items()}


def third_score_loso(third, betas=(PACKAGED_BETA,), test: bool = False):
    """Pooled accuracies of the packaged ``fv_nbnn`` fused with third models' scores.

    ``third(tr, te, cls)`` gives, for each of its rows, scores (len(te), len(cls)), higher for
    likelier classes.  The fused score is the SVM's minus ``beta`` times the packaged bank's
    standardised distances plus ``gamma`` (:data:`GAMMAS`) times the row's standardised scores.

    Returns
    -------
    list of dict
        Per row of ``third``, ``{(beta, gamma): percent correct}`` over the LOSO folds (``test``:
        the test subjects).
    """
    from haul.classifiers.nbnn import standardise
    correct, n = None, 0
    for tr, te in loso_folds(test):
        cls, sc = svm_scores(tr, te)
        zd = standardise(bank_distances({}, tr, te, cls))  # the packaged fv_nbnn's bank
        truth = E.L[te].astype(str)
        rows = third(tr, te, cls)
        correct = correct or [dict.fromkeys([(b, g) for b in betas for g in GAMMAS], 0) for _ in rows]
        for c, s3 in zip(correct, rows):
            z3 = standardise(s3)
            for beta, gm in c:
                c[(beta, gm)] += int((cls[(sc - beta * zd + gm * z3).argmax(1)] == truth).sum())
        n += len(te)
    return [{k: 100 * v / n for k, v in c.items()} for c in correct]


def pair_refine_loso(lams=(0.0, 0.1, 0.2, 0.3, 0.5, 1.0, 2.0, 100.0), C: float = 10.0, test: bool = False) -> dict:
    """Pooled accuracies of the packaged ``fv_nbnn`` whose two best classes are decided again by a
    one-vs-one hinge SVM (C) on the Fisher vectors of those two classes' training records only:
    the first class wins when its fused margin plus ``lam`` times the pair SVM's score is positive.

    Returns
    -------
    dict
        ``{lam: percent correct}`` over the LOSO folds (``test``: the test subjects).
    """
    from sklearn.svm import SVC

    from haul.classifiers.nbnn import standardise
    correct, n = dict.fromkeys(lams, 0), 0
    for tr, te in loso_folds(test):
        cls, sc = svm_scores(tr, te)
        f = sc - PACKAGED_BETA * standardise(bank_distances({}, tr, te, cls))
        R, a, b = fisher_vectors(tr, te)
        K, ytr, truth = R @ R.T, E.L[tr].astype(str), E.L[te].astype(str)
        pairs = {}  # one SVM per pair of classes in the fold
        for k in range(len(te)):
            o = np.argsort(-f[k])
            c1, c2 = cls[o[0]], cls[o[1]]
            idx = np.flatnonzero((ytr == c1) | (ytr == c2))
            if (c1, c2) not in pairs:
                pairs[(c1, c2)] = SVC(kernel="precomputed", C=C).fit(K[np.ix_(a[idx], a[idx])], ytr[idx] == c1)
            p = pairs[(c1, c2)].decision_function(K[np.ix_([b[k]], a[idx])])[0]  # > 0: c1
            for lam in lams:
                correct[lam] += int((c1 if f[k, o[0]] - f[k, o[1]] + lam * p > 0 else c2) == truth[k])
        n += len(te)
    return {lam: 100 * c / n for lam, c in correct.items()}


_FV_FOLD: dict = {}


def fisher_vectors(tr: np.ndarray, te: np.ndarray):
    """The packaged Fisher vectors ``R`` of a fold (``BASE``, the universal GMMs fitted on ``tr``)
    with the rows ``a`` of the records ``tr`` and ``b`` of ``te``; the last fold's kept, so that
    several rows of a fold encode it once."""
    key = (len(tr), int(te[0]), len(te))
    if key not in _FV_FOLD:
        R, _, a, b, _ = E.fold_kernel({**BASE, "lsvc": True}, tr, te)
        _FV_FOLD.clear()
        _FV_FOLD[key] = R, a, b
    return _FV_FOLD[key]


def kernel_svm_scores(K: np.ndarray, tr: np.ndarray, cls: np.ndarray, C: float) -> np.ndarray:
    """Scores (n - len(tr), classes ``cls``) of one-vs-rest hinge SVMs (C) on a precomputed kernel
    ``K`` (n, n) over the records ``tr`` followed by the test records, for a third model."""
    n = len(tr)
    c2, s2 = E.ovr(K[:n, :n], E.L[tr].astype(str), K[n:, :n], C)
    assert list(c2) == list(cls)
    return s2


def third_main(make_third, args) -> None:
    """The command line of a third-model script: ``args`` are rows as JSON objects, for
    ``make_third(rows)`` (the ``third`` of :func:`third_score_loso`); ``--test``: the test
    subjects; ``--small``: the weights 0 / 0.01 / 0.02 / 0.03 / 0.05 / 0.07."""
    global GAMMAS
    test = args[:1] == ["--test"]
    args = args[1:] if test else args
    if args[:1] == ["--small"]:
        GAMMAS, args = (0.0, 0.01, 0.02, 0.03, 0.05, 0.07), args[1:]
    t0 = time.time()
    res = third_score_loso(make_third([json.loads(a) for a in args]), test=test)
    for a, r in zip(args, res):
        print(("test subjects: " if test else "") + a + " " +
              " ".join(f"{'alone' if g > 100 else g}:{v:.1f}" for (_, g), v in r.items()), flush=True)
    print(f"[{time.time() - t0:.0f}s]")


def row_text(arg: str, r: dict, seconds: float) -> str:
    return f"{arg} " + " ".join(f"{'alone' if b > 100 else b}:{v:.1f}" for b, v in r.items()) + f" [{seconds:.0f}s]"


if __name__ == "__main__":
    args = sys.argv[1:]
    if "--lsvc" in args:
        LSVC = True
        args.remove("--lsvc")
    if "--svm" in args:
        _i = args.index("--svm")
        SVM = json.loads(args[_i + 1])
        del args[_i:_i + 2]
    if args[:1] == ["--pairs"]:  # (with --lsvc) the two best classes decided again by a pair SVM, C = args[1:]
        for C in args[1:] or ["10"]:
            t0 = time.time()
            print(row_text(f"--pairs C={C}", pair_refine_loso(C=float(C)), time.time() - t0), flush=True)
        sys.exit(0)
    if args[:1] == ["--bank"]:  # rows of the app's FrameBank, as JSON options
        for arg in args[1:]:
            t0 = time.time()
            print(row_text(arg, bank_loso(json.loads(arg)), time.time() - t0), flush=True)
        sys.exit(0)
    if args[:1] == ["--test"]:  # the test subjects, for rows already chosen by LOSO (default CHOSEN)
        for arg in args[1:] or [json.dumps(CHOSEN)]:
            t0 = time.time()
            print("test subjects:", row_text(arg, bank_loso(json.loads(arg), test=True), time.time() - t0), flush=True)
        sys.exit(0)
    rows = ROWS[int(args[0]):] if args else ROWS  # from row N on
    for o in rows:
        t0 = time.time()
        print(row_text(json.dumps(o), bank_loso(o), time.time() - t0), flush=True)
