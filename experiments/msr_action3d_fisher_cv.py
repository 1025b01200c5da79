"""MSR Action3D, ``encoder=fisher``: choose its hyper-parameters by leave-one-subject-out on the
training subjects only, then report the cross-subject test accuracy of the choice once.

Protocol
--------
* Cross-subject split: train subjects 1, 3, 5, 7, 9; test subjects 2, 4, 6, 8, 10.
* Features: the app's defaults (``features=combined``, shared skeleton, heading body frame),
  computed once and cached in ``--cache`` (an ``.npz`` under /tmp) so repeated runs are cheap.
* Selection: LOSO over the five training subjects (pooled accuracy over the 291 training
  instances).  In every fold the universal GMMs are fitted on the fold's training frames only.
  Greedy, one change at a time from :data:`BASE` (ties: the earlier row); each row's accuracy is
  that of its best ``C`` of :data:`C_GRID` (``classifier=linear_svm``).
* Final: the chosen configuration trained on all training subjects (universal GMMs on their
  frames), tested on the test subjects: all 20 actions and AS1/AS2/AS3 (the subset's records
  alone).  The universal fit on all training frames is timed (one thread).

Usage::

    /work/bin/hpy experiments/msr_action3d_fisher_cv.py [--json /tmp/fisher_cv.json] [--quick]
"""
from __future__ import annotations

import argparse
import copy
import json
import os
import sys
import time
from typing import Dict, List, Optional

import numpy as np
import torch
from omegaconf import OmegaConf

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from haul.align.dtw import pad_sequences  # noqa: E402
from haul.classifiers.linear import LinearSVMClassifier  # noqa: E402
from haul.data.sources.kinect import MSR_ACTION3D_SUBSETS, MsrAction3DSource  # noqa: E402
from haul.encoders.fisher import FisherEncoder  # noqa: E402
from haul.recognition import Recognizer  # noqa: E402
from haul.registry import build_registries  # noqa: E402

TRAIN = ["1", "3", "5", "7", "9"]
TEST = ["2", "4", "6", "8", "10"]
C_GRID = (1.0, 10.0)
#: Starting point of the greedy selection (the prototype's best: K=8, velocity, no time).
BASE = {"K": 8, "velocity": 3.0, "time": False, "pyramid": [1, 2, 3], "representation": ["means", "variances"],
        "power": 0.5, "intra": False, "reg_covar": 1e-3}
#: Greedy stages: each row changes one key (the last row two) of the current choice.
STAGES = [
    ("velocity", [{"velocity": 10.0}]),
    ("K", [{"K": 16}]),
    ("time", [{"time": True}]),
    ("pyramid / intra", [{"pyramid": [1, 2, 3, 4]}, {"intra": True}, {"pyramid": [1, 2, 3, 4], "intra": True}]),
]
#: More rows for a machine with time to spare (``--full``).
MORE_STAGES = [
    ("velocity", [{"velocity": 1.0}]),
    ("K", [{"K": 4}]),
    ("pyramid / parts", [{"pyramid": [1, 2, 4]}, {"representation": ["means", "variances", "priors"]}]),
]
APP = {"skeleton": {"name": "shared", "center": "frame", "scale": "height", "body_frame": "heading",
                    "reference_frames": 10},
       "features": {"name": "combined", "pairs": None, "singularity_fix": True, "positions": None, "hands": None,
                    "velocities": None, "directions": None, "velocity_scale": 1.0},
       "aligner": {"name": "dtw", "length": 200, "window": None, "reference": "medoid"},
       "encoder": {"name": "fisher"}, "classifier": {"name": "linear_svm"}, "mode": {"name": "individual"},
       "seed": 0, "device": "cpu"}


def features(root: str, cache: str):
    """Features (list of (T_i, F, 3) tensors), labels, subjects of all records; cached in ``cache``."""
    if os.path.exists(cache):
        d = np.load(cache, allow_pickle=False)
        off = np.concatenate([[0], np.cumsum(d["lengths"])])
        xi = [torch.from_numpy(d["xi"][off[i]:off[i + 1]]) for i in range(len(d["lengths"]))]
        return xi, d["labels"], d["subjects"]
    reg = build_registries()
    records = MsrAction3DSource(root, min_frames=8).load()
    xi = Recognizer(OmegaConf.create(APP), reg).preprocess(records)
    labels = np.array([r.label for r in records])
    subjects = np.array([r.subject for r in records])
    np.savez(cache, lengths=np.array([x.shape[0] for x in xi]), xi=np.concatenate([x.numpy() for x in xi]),
             labels=labels, subjects=subjects)
    return xi, labels, subjects


def encode(enc_cfg: Dict, xi, fit_idx, seed: int = 0, only=None) -> np.ndarray:
    """Fisher vectors of every sequence (or of ``xi[only]``, the other rows zero) against universal
    GMMs fitted on ``xi[fit_idx]``."""
    enc = FisherEncoder(random_state=seed, **enc_cfg)
    X, lengths = pad_sequences([xi[i] for i in fit_idx])
    enc.fit_universal(X, lengths)
    only = np.arange(len(xi)) if only is None else np.asarray(only)
    X, lengths = pad_sequences([xi[i] for i in only])
    R = enc.transform(X, lengths).double().numpy()
    out = np.zeros((len(xi), R.shape[1]))
    out[only] = R
    return out


def accuracy(R, labels, itr, ite, C) -> float:
    p = LinearSVMClassifier(C=C).fit(R[itr], labels[itr]).predict(R[ite])
    return float(np.mean(p == labels[ite]))


def loso(enc_cfg: Dict, xi, labels, subjects) -> Dict[float, float]:
    """Pooled LOSO accuracy over :data:`TRAIN` for every C of :data:`C_GRID`."""
    correct = {C: 0.0 for C in C_GRID}
    idx = np.flatnonzero(np.isin(subjects, TRAIN))
    for s in TRAIN:
        itr, ite = idx[subjects[idx] != s], idx[subjects[idx] == s]
        R = encode(enc_cfg, xi, itr, only=idx)
        for C in C_GRID:
            correct[C] += accuracy(R, labels, itr, ite, C) * len(ite)
    return {C: v / len(idx) for C, v in correct.items()}


def main(argv: Optional[List[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--root", default=os.environ.get("HAUL_MSR_ACTION3D", "/work/shared/data/msr-action3d"))
    ap.add_argument("--cache", default="/tmp/haul_msr_action3d_combined.npz")
    ap.add_argument("--json", default=None)
    ap.add_argument("--quick", action="store_true", help="only the base row, then the test")
    ap.add_argument("--full", action="store_true", help="also the rows of MORE_STAGES")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    t_start = time.time()
    xi, L, S = features(args.root, args.cache)
    print(f"MSR Action3D: {len(L)} instances; LOSO over training subjects {','.join(TRAIN)} "
          f"({int(np.isin(S, TRAIN).sum())} instances)", flush=True)
    table = []

    def row(stage, cfg):
        t0 = time.time()
        res = loso(cfg, xi, L, S)
        C = max(C_GRID, key=lambda c: (round(res[c], 9), -c))
        table.append({"stage": stage, "encoder": cfg, "cv": res[C], "C": C, "cv_per_C": {str(k): v for k, v in res.items()}})
        print(f"  {stage:16s} {json.dumps(cfg)}  LOSO {100 * res[C]:.1f}% (C={C:g}; "
              + ", ".join(f"C={c:g}: {100 * a:.1f}%" for c, a in res.items()) + f") [{time.time() - t0:.0f}s]", flush=True)
        return table[-1]

    best = row("base", BASE)
    for stage, changes in ([] if args.quick else STAGES + (MORE_STAGES if args.full else [])):
        cands = [best] + [row(stage, {**best["encoder"], **ch}) for ch in changes]
        best = max(cands, key=lambda r: round(r["cv"], 9))
        print(f"  -> {json.dumps(best['encoder'])} (LOSO {100 * best['cv']:.1f}%)", flush=True)
    cfg, C = best["encoder"], best["C"]
    print(f"\nChosen by LOSO on the training subjects: encoder {json.dumps(cfg)}, linear_svm C={C:g}")
    out = {"table": table, "chosen": {"encoder": cfg, "C": C, "cv": best["cv"]}, "test": {}}
    itr_all = np.flatnonzero(np.isin(S, TRAIN))
    enc = FisherEncoder(random_state=0, **cfg)
    X, lengths = pad_sequences([xi[i] for i in itr_all])
    wall, cpu = time.perf_counter(), time.process_time()
    enc.fit_universal(X, lengths)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    print(f"universal GMM fit on all {int(lengths.sum())} training frames ({len(itr_all)} sequences): "
          f"{wall:.2f} s wall, {cpu:.2f} s CPU, one thread")
    out["universal_fit_seconds"] = {"wall": wall, "cpu": cpu, "frames": int(lengths.sum())}
    print("Test (train 1,3,5,7,9 -> test 2,4,6,8,10):")
    for name, classes in [("all 20", None)] + list(MSR_ACTION3D_SUBSETS.items()):
        m = np.ones(len(L), bool) if classes is None else np.isin(L, classes)
        sub = [xi[i] for i in np.flatnonzero(m)]
        Lm, Sm = L[m], S[m]
        itr, ite = np.flatnonzero(np.isin(Sm, TRAIN)), np.flatnonzero(np.isin(Sm, TEST))
        acc = accuracy(encode(cfg, sub, itr), Lm, itr, ite, C)
        out["test"][name] = {"accuracy": acc, "n_test": int(len(ite))}
        print(f"  {name:7s} {100 * acc:5.1f}% on {len(ite)} test instances", flush=True)
    print(f"total {time.time() - t_start:.0f}s")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
