"""Can the recognizer tell that a person is doing none of the actions it knows?  Leave-one-subject-
out on the training subjects only (the test subjects are not read).

A live recognizer names one of its classes for every window, whatever the person does.  Saying
"none of these" needs a score that is lower for actions it was not trained on.  This measures
the simplest one, the window's best class score, in an open-set protocol:

* the classes are split into 4 folds (class ``i`` in fold ``i mod 4``); for each class fold and
  each held-out training subject, the recognizer of ``stream_eval.py`` (``--classifier``,
  default ``fv_nbnn``) is trained on the other training subjects' recordings of the *other*
  class folds (the known classes, 3/4 of them);
* the held-out subject's recordings are cut into windows of ``--window`` frames (the live
  window, 20 at the model's rate), one every 5 frames; each window's best class score is its
  score of being known;
* pooled over the folds: the AUROC of that score between windows of known classes and windows
  of the unknown ones (0.5: no better than chance), and, for a threshold set on the *training*
  windows (the ``--quantile`` of their best scores, so that that fraction of the known training
  windows would be refused), the fraction of held-out known windows kept and of unknown windows
  refused, and the accuracy of the known windows kept.

Two density-like scores are measured beside it: the universal GMMs' log-density of the window's
frame points (:func:`mean_log_density`: how much its frames look like any training frame), and,
with ``classifier=fv_nbnn``, the window's NBNN distance to its nearest class (before the fusion
standardises the distances over the classes), its threshold the ``1 - quantile`` of the
training windows' distances.

Measured 2026-12-24, one run each, windows of 20 frames, the training windows' 5 % quantile
(MSR Action3D: 3825 known / 1275 unknown windows; synthetic: 11 847 / 3949):

    score                         AUROC   known kept   unknown refused   known kept and right
    MSR Action3D, fv_nbnn         0.717   84.3 %       37.6 %            70.9 %
    MSR Action3D, linear_svm      0.697   89.6 %       23.2 %            65.0 %
    MSR Action3D, NBNN distance   0.592   88.3 %       15.9 %
    MSR Action3D, GMM density     0.521   92.9 %        8.8 %
    synthetic, fv_nbnn            0.871   92.1 %       44.0 %            87.8 %
    synthetic, NBNN distance      0.680   78.4 %       47.8 %
    synthetic, GMM density        0.667   93.8 %       27.4 %

``--knn`` adds a score that uses every direction of the Fisher vectors, not only those the SVM
weighs: the cosine similarity of the window's Fisher vector to its nearest training window's
(1-NN).  Measured 2026-12-25, one run, ``--data
msr_action3d --classifier linear_svm --knn``: pooled AUROC 0.589 (mean over the 20 folds
0.596), against 0.697 (0.706) for the best class score of the same run; it is better in some
folds (class fold 2, subject 3: 0.680 against 0.562) and far worse in others (class fold 3,
subject 7: 0.487 against 0.741).  The unknown actions' windows are as near the known ones' as
those are to each other.

A threshold on these scores would refuse less than half of the windows of actions it does not
know, and 8 to 16 % of those it does: the actions left out are other arm and body motions,
which score like the known ones, and whose frames are poses the training frames hold too (the
densities do worse than the discriminative score).  So haul has no "none of these" label yet; a
better score of being known (a model of rest and of other motion, trained on such recordings) is
future work.

Usage::

    /work/bin/hpy experiments/open_set_cv.py [--data msr_action3d|synthetic] [--classifier fv_nbnn]
        [--window 20] [--quantile 0.05] [--knn]
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from stream_eval import CFG, datasets, fit_fast  # noqa: E402

from haul.estimators._config import group_config  # noqa: E402
from haul.registry import build_registries  # noqa: E402

CLASS_FOLDS = 4
STRIDE = 5


def auroc(pos: np.ndarray, neg: np.ndarray) -> float:
    """P(a positive scores above a negative), ties counting half (scikit-learn's ROC AUC)."""
    from sklearn.metrics import roc_auc_score

    return float(roc_auc_score(np.r_[np.ones(len(pos)), np.zeros(len(neg))], np.r_[pos, neg]))


def window_scores(fast, records, window: int):
    """The class scores of every window of ``window`` frames (one every :data:`STRIDE`) of
    every record, at the model's rate, shape (n, n_classes), each window's record label, and
    with ``classifier=fv_nbnn`` each window's NBNN distance to its nearest class (the mean
    squared distance of its frames to that class's nearest training frames, before the fusion
    standardises the distances over the classes), shape (n,) (else None)."""
    import haul.classifiers.nbnn as nbnn
    import haul.fast as fastmod

    scores, labels, nearest, loglik = [], [], [], []
    fuse, encode = nbnn.fuse, fastmod._encode_points

    def keep(svm, distances, beta):  # the fast path's fusion, its raw distances kept
        nearest.append(float(np.min(distances)))
        return fuse(svm, distances, beta)

    def density(pts, times, gmm, *a):  # the Fisher encoder's points, their log-density kept
        loglik.append(mean_log_density(pts, gmm))
        return encode(pts, times, gmm, *a)

    nbnn.fuse, fastmod._encode_points = keep, density
    try:
        for r in records:
            pos = r.at_fps(fast.fps).positions.astype(np.float64)
            for s0 in range(0, max(len(pos) - window, 0) + 1, STRIDE):
                scores.append(fast.score_positions(pos[s0:s0 + window], r.skeleton))
                labels.append(r.label)
    finally:
        nbnn.fuse, fastmod._encode_points = fuse, encode
    assert len(loglik) == len(scores)
    return np.array(scores), labels, (np.array(nearest) if len(nearest) == len(scores) else None), np.array(loglik)


def window_vectors(fast, records, window: int) -> np.ndarray:
    """The L2-normalised Fisher vector of every window of ``window`` frames (one every
    :data:`STRIDE`) of every record, as :func:`window_scores` cuts them, shape (n, R)."""
    out = []
    for r in records:
        pos = r.at_fps(fast.fps).positions.astype(np.float64)
        for s0 in range(0, max(len(pos) - window, 0) + 1, STRIDE):
            v = fast.encode(fast.features(fast.positions(pos[s0:s0 + window], r.skeleton))).astype(np.float32)
            out.append(v / max(float(np.linalg.norm(v)), 1e-12))
    return np.array(out)


def nearest_similarity(fast, records, train, window: int) -> np.ndarray:
    """Each window of ``records``: the cosine similarity of its Fisher vector to the nearest
    training window's (of ``train``), shape (n,)."""
    return (window_vectors(fast, records, window) @ window_vectors(fast, train, window).T).max(1)


def mean_log_density(pts: np.ndarray, gmm) -> float:
    """The mean over a window's frames of the universal GMMs' log-density of its points ``pts``
    (F, D, T), summed over the F features (up to a constant): how much the window's frames look
    like the training frames, whatever their class."""
    w, mu, isd = (np.asarray(gmm[k], np.float64) for k in ("weights", "means", "inv_sd"))
    x = np.asarray(pts, np.float64).transpose(0, 2, 1)  # (F, T, D)
    d2 = (((x[:, :, None, :] - mu[:, None]) * isd[:, None]) ** 2).sum(-1)  # (F, T, K)
    comp = np.asarray(gmm["log_norm"], np.float64)[:, None] - 0.5 * d2
    m = comp.max(-1, keepdims=True)
    return float((m[..., 0] + np.log(np.exp(comp - m).sum(-1))).sum(0).mean())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", default=None, help="one dataset only (msr_action3d or synthetic)")
    ap.add_argument("--classifier", default="fv_nbnn", choices=["linear_svm", "fv_nbnn"])
    ap.add_argument("--window", type=int, default=20, help="frames per window at the model's rate")
    ap.add_argument("--quantile", type=float, default=0.05, help="the threshold: this quantile of the training "
                                                                   "windows' best scores")
    ap.add_argument("--knn", action="store_true", help="also the cosine similarity of a window's Fisher vector to "
                                                       "its nearest training window's (AUROC only)")
    args = ap.parse_args(argv)
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(1)
    threadpool_limits(1)
    cfg = {**CFG, "classifier": group_config("classifier", args.classifier)}
    reg = build_registries()
    shared = Path(os.environ.get("HAUL_SHARED", Path(__file__).resolve().parents[2] / "shared"))
    for name, recs, train_subj, _test in datasets(shared):
        if args.data and name != args.data:
            continue
        classes = sorted({r.label for r in recs})
        known_best, unknown_best, kept_right, n_known, thresholds = [], [], 0, 0, []
        kept, refused = 0, 0
        near_known, near_unknown, near_kept, near_refused = [], [], 0, 0
        ll_known, ll_unknown, ll_kept, ll_refused = [], [], 0, 0
        nn_known, nn_unknown = [], []
        for cf in range(CLASS_FOLDS):
            unknown = set(classes[cf::CLASS_FOLDS])
            for h in sorted(train_subj, key=int):
                t0 = time.perf_counter()
                train = [r for r in recs if r.subject in train_subj and r.subject != h and r.label not in unknown]
                fast = fit_fast(cfg, reg, train)
                tr_sc, _, tr_near, tr_ll = window_scores(fast, train, args.window)
                thr = float(np.quantile(tr_sc.max(1), args.quantile))
                thresholds.append(thr)
                sc, labels, near, ll = window_scores(fast, [r for r in recs if r.subject == h], args.window)
                best = sc.max(1)
                is_known = np.array([lab not in unknown for lab in labels])
                pred = np.array(fast.classes)[sc.argmax(1)]
                known_best.append(best[is_known])
                unknown_best.append(best[~is_known])
                lthr = float(np.quantile(tr_ll, args.quantile))  # the log-density, its threshold as the best score's
                ll_known.append(ll[is_known])
                ll_unknown.append(ll[~is_known])
                ll_kept += int((ll[is_known] >= lthr).sum())
                ll_refused += int((ll[~is_known] < lthr).sum())
                if near is not None:  # the NBNN distance, its threshold the same quantile of the training windows'
                    dthr = float(np.quantile(tr_near, 1.0 - args.quantile))
                    near_known.append(-near[is_known])
                    near_unknown.append(-near[~is_known])
                    near_kept += int((near[is_known] <= dthr).sum())
                    near_refused += int((near[~is_known] > dthr).sum())
                if args.knn:
                    sim = nearest_similarity(fast, [r for r in recs if r.subject == h], train, args.window)
                    nn_known.append(sim[is_known])
                    nn_unknown.append(sim[~is_known])
                keep = best >= thr
                kept += int(keep[is_known].sum())
                refused += int((~keep[~is_known]).sum())
                kept_right += int((keep & is_known & (pred == np.array(labels))).sum())
                n_known += int(is_known.sum())
                print(f"{name} class fold {cf} (unknown {sorted(unknown)}), held-out subject {h}: "
                      f"{int(is_known.sum())} / {int((~is_known).sum())} windows, AUROC "
                      f"{auroc(best[is_known], best[~is_known]):.3f}"
                      + (f", 1-NN {auroc(nn_known[-1], nn_unknown[-1]):.3f}" if args.knn else "")
                      + f" ({time.perf_counter() - t0:.0f} s)", flush=True)
        kb, ub = np.concatenate(known_best), np.concatenate(unknown_best)
        print(f"\n{name}: {len(kb)} known / {len(ub)} unknown windows of {args.window} frames, pooled AUROC "
              f"{auroc(kb, ub):.3f}; at the training windows' {args.quantile:g} quantile: known kept "
              f"{100 * kept / len(kb):.1f} %, unknown refused {100 * refused / len(ub):.1f} %, known kept and right "
              f"{100 * kept_right / n_known:.1f} % of the known (threshold median {np.median(thresholds):.3f})")
        lk, lu = np.concatenate(ll_known), np.concatenate(ll_unknown)
        print(f"{name}: the universal GMMs' log-density of the window's frames instead: pooled AUROC "
              f"{auroc(lk, lu):.3f}; at the training windows' {args.quantile:g} quantile: known kept "
              f"{100 * ll_kept / len(lk):.1f} %, unknown refused {100 * ll_refused / len(lu):.1f} %")
        if nn_known:
            print(f"{name}: the 1-NN cosine similarity of the Fisher vectors instead: pooled AUROC "
                  f"{auroc(np.concatenate(nn_known), np.concatenate(nn_unknown)):.3f}, mean over the folds "
                  f"{np.mean([auroc(a, b) for a, b in zip(nn_known, nn_unknown)]):.3f} (the best class score's: "
                  f"{np.mean([auroc(a, b) for a, b in zip(known_best, unknown_best)]):.3f})")
        if near_known:
            nk, nu = np.concatenate(near_known), np.concatenate(near_unknown)
            print(f"{name}: the NBNN distance to the nearest class instead: pooled AUROC {auroc(nk, nu):.3f}; at the "
                  f"training windows' {1 - args.quantile:g} quantile: known kept {100 * near_kept / len(nk):.1f} %, "
                  f"unknown refused {100 * near_refused / len(nu):.1f} %")
    return 0


if __name__ == "__main__":
    sys.exit(main())
