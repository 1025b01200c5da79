"""MSR Action3D: choose features / GMM representation / SVM by cross-validation on the training
subjects only, then report the cross-subject test accuracy of the chosen configuration once.

Protocol
--------
* Cross-subject split: train subjects 1, 3, 5, 7, 9; test subjects 2, 4, 6, 8, 10; all 20 actions.
* Selection: leave-one-subject-out (LOSO) over the five training subjects (5 folds, pooled
  accuracy over the 291 training instances).  Test subjects are not touched until the end.
* Every candidate row gets its own SVM grid (``C`` x ``gamma``, with ``gamma = factor / R``:
  the factor times scikit-learn's ``"scale"`` value on standardised inputs of length ``R``);
  the row's CV accuracy is that of its best grid point, averaged over the GMM seeds
  :data:`CV_SEEDS` (0 and 1) to damp the noise of the GMMs' random initialisation.
* Greedy stages, each starting from the previous stage's winner (ties: the shorter
  representation, then the earlier row):

  A. GMM representation parts / ``reg_covar`` / init on the paper's features ξ alone;
  B. feature sets (:class:`haul.features.combined.CombinedFeatures` blocks);
  C. ``K`` and ``reg_covar`` around the current choice;
  D. skeleton normalisation (body frame).

* Final: the chosen configuration (and its chosen SVM ``C``/``gamma``) trained on all training
  subjects, tested on the test subjects: all 20 actions and the 8-action subsets AS1/AS2/AS3
  (same configuration; the subset's records alone, as ``dataset.classes=[...]`` in the app).
  The same numbers come from ``python -m haul +dataset=msr_action3d features=combined
  encoder.reg_covar=0.01 encoder.representation=[means,priors,covariances] classifier.C=1000
  classifier.gamma=<0.003/R>`` (R = 5100 for the chosen configuration).

Everything is seeded (GMM ``random_state=0``, SVM ``random_state=0``) and single-threaded.
Runs in 3.5 minutes on one idle core (6.5 minutes on a loaded machine).

Usage::

    /work/venv/bin/python experiments/msr_action3d_cv.py [--root /work/shared/data/msr-action3d] [--json out.json]
"""
from __future__ import annotations

import argparse
import copy
import json
import logging
import os
import sys
import time
from typing import Dict, List, Tuple

import numpy as np
import torch
from omegaconf import OmegaConf
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler
from sklearn.svm import SVC

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from haul.data.sources.kinect import MSR_ACTION3D_SUBSETS, MsrAction3DSource  # noqa: E402
from haul.recognition import Recognizer  # noqa: E402
from haul.registry import build_registries  # noqa: E402

TRAIN = ["1", "3", "5", "7", "9"]
TEST = ["2", "4", "6", "8", "10"]
C_GRID = (10.0, 100.0, 1000.0)
GAMMA_FACTORS = (0.003, 0.01, 0.03, 0.1, 0.3, 1.0)
#: GMM seeds averaged in the selection (the final test uses the app's seed 0 only).
CV_SEEDS = (0, 1)

#: The current defaults of the haul app (config/*.yaml): the baseline (55.6 % on the test subjects).
BASE = {
    "skeleton": {"name": "shared", "center": "frame", "scale": "height", "body_frame": "heading",
                 "reference_frames": 10},
    "features": {"name": "limb_diff", "pairs": None, "singularity_fix": True},
    "aligner": {"name": "dtw", "length": 200, "window": None, "reference": "medoid"},
    "encoder": {"name": "gmm", "K": 10, "init": "kmeans++", "reg_covar": 1e-4, "tol": 1e-3, "max_iter": 100,
                "representation": ["means"]},
    "classifier": {"name": "svm", "C": 10.0, "gamma": "scale", "grid_search": False},
    "mode": {"name": "individual"},
    "seed": 0,
    "device": "cpu",
}

#: CombinedFeatures blocks, spelled out (independent of the class defaults).
BLOCKS = {"xi": ("pairs", None), "pos": ("positions", "positions"), "hands": ("hands", "hands"),
          "vel": ("velocities", "arms"), "dirs": ("directions", "bones")}


def features(*names: str) -> Dict:
    """``combined`` features config with exactly the named blocks (see :data:`BLOCKS`)."""
    cfg = {"name": "combined", "pairs": [], "positions": [], "hands": [], "velocities": [], "directions": []}
    for n in names:
        key, value = BLOCKS[n]
        cfg[key] = value
    return cfg


XI_ONLY = features("xi")


def with_(cfg: Dict, **groups) -> Dict:
    """A copy of ``cfg`` with the given groups' keys updated (``features`` replaced whole)."""
    out = copy.deepcopy(cfg)
    for g, v in groups.items():
        if g == "features":
            out[g] = copy.deepcopy(v)
        else:
            out[g].update(v)
    return out


class Bench:
    """Records loaded once; representations cached by configuration."""

    def __init__(self, root: str) -> None:
        self.reg = build_registries()
        self.records = MsrAction3DSource(root, min_frames=8).load()
        self.labels = np.array([r.label for r in self.records])
        self.subjects = np.array([r.subject for r in self.records])
        self._cache: Dict[str, np.ndarray] = {}

    def reps(self, cfg: Dict, classes=None) -> np.ndarray:
        """Representations of all records, or (``classes``) of those records only, encoded in
        one batch as ``python -m haul ... dataset.classes=[...]`` does (the GMMs' random
        initialisation depends on the batch, so this matches the app to the last digit)."""
        key = json.dumps({**{k: cfg[k] for k in ("skeleton", "features", "encoder", "seed")}, "classes": classes},
                         sort_keys=True)
        if key not in self._cache:
            m = self.mask(classes)
            rec = Recognizer(OmegaConf.create(cfg), self.reg)
            xi = rec.preprocess([r for r, keep in zip(self.records, m) if keep])
            samples = rec.samples(xi, self.labels[m].tolist(), self.subjects[m].tolist())
            self._cache[key] = rec.represent(samples)
        return self._cache[key]

    def mask(self, classes=None) -> np.ndarray:
        return np.ones(len(self.labels), bool) if classes is None else np.isin(self.labels, classes)


def svm(C: float, gamma: float, seed: int = 0):
    """The pipeline of :class:`haul.classifiers.svm.SVMClassifier` (StandardScaler + RBF SVC, ovo)."""
    return make_pipeline(StandardScaler(), SVC(C=C, gamma=gamma, kernel="rbf", decision_function_shape="ovo",
                                               random_state=seed))


def loso(R: np.ndarray, labels: np.ndarray, subjects: np.ndarray) -> Tuple[float, Tuple[float, float], Dict]:
    """LOSO over :data:`TRAIN` for every grid point; returns (best accuracy, (C, factor), all).

    Same model as :func:`svm` (standardise on the fold's training part, RBF SVC), computed with
    a precomputed kernel: the squared distances of a fold are computed once and every
    ``gamma`` and ``C`` of the grid reuses them.
    """
    idx = np.flatnonzero(np.isin(subjects, TRAIN))
    correct = {(C, f): 0 for C in C_GRID for f in GAMMA_FACTORS}
    for s in TRAIN:
        tr, te = idx[subjects[idx] != s], idx[subjects[idx] == s]
        sc = StandardScaler().fit(R[tr])
        A, B = sc.transform(R[tr]), sc.transform(R[te])
        n2a, n2b = (A * A).sum(1), (B * B).sum(1)
        D_tr = np.maximum(n2a[:, None] + n2a[None] - 2 * A @ A.T, 0.0)
        D_te = np.maximum(n2b[:, None] + n2a[None] - 2 * B @ A.T, 0.0)
        for f in GAMMA_FACTORS:
            g = f / R.shape[1]
            K_tr, K_te = np.exp(-g * D_tr), np.exp(-g * D_te)
            for C in C_GRID:
                p = SVC(C=C, kernel="precomputed", decision_function_shape="ovo", random_state=0).fit(
                    K_tr, labels[tr]).predict(K_te)
                correct[(C, f)] += int((p == labels[te]).sum())
    res = {k: v / len(idx) for k, v in correct.items()}
    best = max(res, key=lambda k: (res[k], -k[0], k[1]))  # ties: smaller C, then larger gamma
    return res[best], best, res


def test_accuracy(R, labels, subjects, C, gamma) -> Tuple[float, int]:
    """Train on :data:`TRAIN`, accuracy on :data:`TEST`."""
    tr = np.flatnonzero(np.isin(subjects, TRAIN))
    te = np.flatnonzero(np.isin(subjects, TEST))
    p = svm(C, gamma).fit(R[tr], labels[tr]).predict(R[te])
    return float(np.mean(p == labels[te])), len(te)


def describe(cfg: Dict) -> str:
    f, e, s = cfg["features"], cfg["encoder"], cfg["skeleton"]
    if f["name"] == "limb_diff":
        feats = "xi"
    else:
        feats = "+".join(n for n, (k, _) in BLOCKS.items() if f.get(k) != [])
    return (f"{feats:22s} {'+'.join(p[:4] for p in e['representation']):14s} K={e['K']:<3d} reg={e['reg_covar']:<7g} "
            f"{e['init']:9s} bf={s['body_frame']}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--root", default=os.environ.get("HAUL_MSR_ACTION3D", "/work/shared/data/msr-action3d"))
    ap.add_argument("--json", default=None, help="write the tables and results here")
    ap.add_argument("--cv-only", action="store_true", help="stop after the selection (no test evaluation)")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    torch.manual_seed(0)
    logging.basicConfig(level=logging.WARNING)
    t_start = time.time()
    bench = Bench(args.root)
    L, S = bench.labels, bench.subjects
    n_tr = int(np.isin(S, TRAIN).sum())
    print(f"MSR Action3D: {len(L)} instances, {len(set(L))} actions; training subjects {','.join(TRAIN)} "
          f"({n_tr} instances) for LOSO selection; test subjects {','.join(TEST)}")
    table: List[Dict] = []

    def evaluate(stage: str, cfg: Dict) -> Dict:
        t0 = time.time()
        grids = []
        for seed in CV_SEEDS:
            R = bench.reps({**cfg, "seed": seed})
            grids.append(loso(R, L, S)[2])
        mean = {k: float(np.mean([g[k] for g in grids])) for k in grids[0]}
        C, f = max(mean, key=lambda k: (round(mean[k], 9), -k[0], k[1]))  # ties: smaller C, larger gamma
        acc = mean[(C, f)]
        row = {"stage": stage, "config": cfg, "desc": describe(cfg), "R": int(R.shape[1]), "cv": acc, "C": C,
               "gamma_factor": f, "cv_per_seed": [g[(C, f)] for g in grids], "seconds": time.time() - t0}
        table.append(row)
        print(f"  {stage}  {row['desc']}  R={row['R']:<5d} LOSO {100 * acc:5.1f}% "
              f"({'/'.join(f'{100 * a:.1f}' for a in row['cv_per_seed'])})  C={C:g} gamma={f:g}/R  "
              f"[{row['seconds']:.0f}s]", flush=True)
        return row

    def pick(rows: List[Dict]) -> Dict:
        best = max(rows, key=lambda r: (round(r["cv"], 6), -r["R"]))
        print(f"  -> {best['desc']}  (LOSO {100 * best['cv']:.1f}%)", flush=True)
        return best

    print("\nA. GMM representation on the paper's features xi (limb differences only)")
    base_xi = with_(BASE, features=XI_ONLY)
    rows = [evaluate("A", BASE)]  # the current default pipeline, for reference
    for enc in ({"reg_covar": 1e-2},
                {"reg_covar": 1e-2, "representation": ["means", "priors"]},
                {"reg_covar": 1e-2, "representation": ["means", "covariances"]},
                {"reg_covar": 1e-2, "representation": ["means", "priors", "covariances"]},
                {"reg_covar": 1e-2, "representation": ["means", "covariances"], "init": "time_bins"}):
        rows.append(evaluate("A", with_(base_xi, encoder=enc)))
    cur = pick(rows)["config"]

    print("\nB. feature sets (CombinedFeatures blocks)")
    rows = [r for r in table if r["config"] == cur]
    for names in (("xi", "pos"), ("xi", "pos", "hands"), ("xi", "pos", "hands", "vel"), ("xi", "pos", "hands", "dirs"),
                  ("xi", "pos", "hands", "vel", "dirs"), ("pos", "hands", "dirs"), ("xi", "hands", "vel", "dirs")):
        rows.append(evaluate("B", with_(cur, features=features(*names))))
    cur = pick(rows)["config"]

    print("\nC. K and reg_covar")
    rows = [r for r in table if r["config"] == cur]
    K0, r0 = cur["encoder"]["K"], cur["encoder"]["reg_covar"]
    for enc in ({"K": max(2, K0 - 4)}, {"K": K0 + 4}, {"reg_covar": r0 / 2}, {"reg_covar": r0 * 2}):
        rows.append(evaluate("C", with_(cur, encoder=enc)))
    cur = pick(rows)["config"]

    print("\nD. skeleton normalisation")
    rows = [r for r in table if r["config"] == cur]
    for bf in ("none", "first"):
        if bf != cur["skeleton"]["body_frame"]:
            rows.append(evaluate("D", with_(cur, skeleton={"body_frame": bf})))
    chosen = pick(rows)
    cfg = chosen["config"]
    C, f = chosen["C"], chosen["gamma_factor"]
    gamma = f / chosen["R"]
    print(f"\nChosen by LOSO on the training subjects: {chosen['desc']}\n  R={chosen['R']}, SVM C={C:g}, "
          f"gamma={f:g}/R={gamma:.6g}; LOSO accuracy {100 * chosen['cv']:.1f}%")
    print("  features:", json.dumps(cfg["features"]))
    print("  encoder: ", json.dumps(cfg["encoder"]))
    print("  skeleton:", json.dumps(cfg["skeleton"]))
    out = {"table": [{k: v for k, v in r.items()} for r in table],
           "chosen": {"config": cfg, "C": C, "gamma_factor": f, "gamma": gamma, "R": chosen["R"], "cv": chosen["cv"]}}

    if not args.cv_only:
        print("\nTest (train 1,3,5,7,9 -> test 2,4,6,8,10), chosen configuration, GMM seed 0 (the app's):")
        results = {}
        for name, classes in [("all 20", None)] + [(k, v) for k, v in MSR_ACTION3D_SUBSETS.items()]:
            m = bench.mask(classes)
            R = bench.reps(cfg, classes)
            acc, n = test_accuracy(R, L[m], S[m], C, gamma)
            cv_sub = loso(R, L[m], S[m])[2][(C, f)]
            results[name] = {"test": acc, "n_test": n, "loso": cv_sub}
            print(f"  {name:7s} test {100 * acc:5.1f}% on {n:3d} instances   (training-subject LOSO at the same "
                  f"C/gamma: {100 * cv_sub:.1f}%)")
        base_acc, _ = test_accuracy(bench.reps(BASE), L, S, BASE["classifier"]["C"], "scale")
        print(f"  reference, current defaults (xi, means, reg_covar=1e-4, C=10, gamma=scale): {100 * base_acc:.1f}%")
        spread = [test_accuracy(bench.reps({**cfg, "seed": sd}), L, S, C, gamma)[0] for sd in (1, 2)]
        print(f"  spread over the GMM initialisation (not used for any choice): all 20 with seeds 1, 2: "
              f"{', '.join(f'{100 * a:.1f}%' for a in spread)}")
        out["test"] = results
        out["test_baseline_defaults"] = base_acc
        out["test_other_seeds"] = spread
    print(f"\ntotal {time.time() - t_start:.0f}s")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1, default=str)
    return 0


if __name__ == "__main__":
    sys.exit(main())
