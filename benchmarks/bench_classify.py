"""Benchmark: one raw sequence to its label, side by side, one thread.

Paths, all trained on the same training subjects and timed on the same test recordings, one
recording at a time (raw positions in, label out, everything in between included):

* ``fast``: :class:`haul.fast.FastRecognizer` (``encoder=fisher features=combined_arms
  classifier=linear_svm``, the packaged options): normalisation, features, one E-step against
  the universal GMMs (from moments, :func:`haul.fast.fisher_vector`), one matrix-vector product;
* ``fast_unfolded``: the same model with the features computed by the app's normalisation and
  extractor (:meth:`haul.fast.FastRecognizer.feature_values` without the folded product), for
  the gain of folding;
* ``fast_nbnn``: the same with ``classifier=fv_nbnn`` (the SVM fused with NBNN over the frames:
  one projection of the frame points and one product with the frame bank more);
* ``gmm``: the per-sample path (``encoder=gmm classifier=svm``, the app's paper method):
  :meth:`haul.recognition.Recognizer.predict_records` fits 34 GMMs by EM per activity;
* ``minirocket``: aeon's ``MiniRocketClassifier`` (when ``aeon`` is installed: the ``bench``
  extra) on the same normalised shared-skeleton positions (48 channels) resampled to
  ``--length`` frames.

Prints the median wall and thread-CPU milliseconds per activity, the test accuracy of each
path, and the ratios against the fast path.  First, right after training, it times the
universal GMM fit alone (``encoder=fisher``: 30 diagonal GMMs of K = 16 on all training
frames), median of ``--fit-repeat`` fits, on one and on two threads, against scikit-learn's
``GaussianMixture`` (compiled; one fit per feature, the same K, ``reg_covar``, ``tol`` and
``max_iter``, its k-means++ seeding without Lloyd iterations, which is cheaper than haul's),
with the mean log-likelihood per frame of both.  Then it times the linear SVM's fit on the
training Fisher vectors, haul's Gram-matrix Newton solver against scikit-learn's ``LinearSVC``
(liblinear, compiled; the same problem, C and ``max_iter``, its default tolerance), median of
``--svm-repeat`` fits each, with their primal objectives.  Data (``--data``): MSR Action3D from ``$HAUL_SHARED``
(train subjects 1,3,5,7,9, test 2,4,6,8,10), else the synthetic dataset; or HDM05 (train bd, bk,
test dg); ``--features`` the fast paths' feature set (``combined_arms``; the app's default
``combined`` has unit bone directions, folded as well).

Usage::

    /work/bin/hpy benchmarks/bench_classify.py [--limit 60] [--gmm-limit 20] [--fit-repeat 3] [--svm-repeat 3] [--json out.json]
    /work/bin/hpy benchmarks/bench_classify.py --data hdm05 --features combined   # the app's HDM05 features
    /work/bin/hpy benchmarks/bench_classify.py --stages   # also what each stage of fast_nbnn costs (stage_costs)
"""
from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Callable, Dict

import numpy as np
import torch
from omegaconf import OmegaConf

from haul.align.dtw import pad_sequences
from haul.estimators._config import group_config
from haul.fast import FastRecognizer
from haul.mixture import BatchedGMM
from haul.preprocess import shared_positions
from haul.recognition import Recognizer
from haul.registry import build_registries

SKELETON = {"name": "shared", "center": "frame", "scale": "height", "body_frame": "heading", "reference_frames": 10}
FEATURES = group_config("features", "combined")  # the app's defaults (haul.schema), as the app runs them
BASE = {"skeleton": SKELETON, "features": FEATURES, "aligner": {"name": "dtw", "length": 200},
        "mode": {"name": "individual"}, "seed": 0, "device": "cpu"}


def load(shared: Path, data: str = "auto"):
    """(name, train records, test records): MSR Action3D (``auto`` when it is in ``shared``),
    HDM05 (subjects bd, bk -> dg, one leave-one-subject-out fold) or the synthetic dataset."""
    if data == "hdm05":
        from haul.data.sources.mocap import Hdm05Source

        recs = Hdm05Source(str(shared / "data" / "hdm05"), downsample=4, progress=False).load()
        return "hdm05", [r for r in recs if r.subject in {"bd", "bk"}], [r for r in recs if r.subject == "dg"]
    root = shared / "data" / "msr-action3d"
    if data == "msr_action3d" and not root.is_dir():
        raise SystemExit(f"bench_classify: no MSR Action3D at {root}")
    if root.is_dir() and data in ("auto", "msr_action3d"):
        from haul.data.sources.kinect import MsrAction3DSource

        recs = MsrAction3DSource(str(root), min_frames=8, progress=False).load()
        return ("msr_action3d", [r for r in recs if r.subject in {"1", "3", "5", "7", "9"}],
                [r for r in recs if r.subject in {"2", "4", "6", "8", "10"}])
    from haul.data.synthetic import SyntheticSource

    recs = SyntheticSource(progress=False).load()
    return "synthetic", [r for r in recs if int(r.subject) <= 4], [r for r in recs if int(r.subject) > 4]


def train(cfg: Dict, reg, records, with_reps: bool = False):
    """A recognizer fitted on ``records`` (and, ``with_reps``, its training representations)."""
    rec = Recognizer(OmegaConf.create(cfg), reg)
    xi = rec.preprocess(records)
    samples = rec.samples(xi, [r.label for r in records], [r.subject for r in records])
    reps = rec.represent(samples, keep=True, fit_on=range(len(samples)) if rec.universal else None)
    rec = rec.fit(reps, [s.label for s in samples], [s.subject for s in samples], samples)
    return (rec, reps) if with_reps else rec


def svm_fit(reps: np.ndarray, labels, test_reps: np.ndarray, repeat: int, C: float = 10.0,
            max_iter: int = 5000) -> Dict[str, Dict]:
    """Median wall seconds of fitting the linear SVM on the training Fisher vectors ``reps``
    (n, R): haul's :class:`haul.classifiers.linear.LinearSVMClassifier` (Newton's method on the
    Gram matrix) against scikit-learn's ``LinearSVC`` (liblinear's dual coordinate descent, its
    default tolerance), the same ``C`` and ``max_iter``; with each one's primal objective and
    the share of ``test_reps`` labelled alike."""
    from sklearn.svm import LinearSVC

    from haul.classifiers.linear import LinearSVMClassifier, squared_hinge_primal

    y = np.asarray(labels)
    fits = {"haul, Gram-matrix Newton": lambda: LinearSVMClassifier(C=C, max_iter=max_iter).fit(reps, y),
            "scikit-learn LinearSVC": lambda: LinearSVC(C=C, max_iter=max_iter, random_state=0).fit(reps, y)}
    secs, models = {k: [] for k in fits}, {}
    for _ in range(repeat):  # interleaved
        for k, fit in fits.items():
            t0 = time.perf_counter()
            models[k] = fit()
            secs[k].append(time.perf_counter() - t0)
    out, labels_of = {}, {}
    for k, m in models.items():
        labels_of[k] = np.asarray(m.predict(test_reps))
        out[k] = {"seconds": float(np.median(secs[k])),
                  "primal": squared_hinge_primal(m.coef_, m.intercept_, m.classes_, reps, y, C)}
    ours, ref = labels_of.values()
    for v in out.values():
        v["same_test_labels"] = float(np.mean(ours == ref))
    return out


def timed(fns: Dict[str, Callable], records, repeat: int) -> Dict[str, Dict]:
    """Median wall / thread-CPU ms per record and accuracy of every path, interleaved: each
    record runs through every path in turn, ``repeat`` rounds, so that all paths see the same
    machine load (this machine is shared and noisy)."""
    wall = {k: [] for k in fns}
    cpu = {k: [] for k in fns}
    labels = {k: [] for k in fns}
    for r in records:
        w = {k: [] for k in fns}
        c = {k: [] for k in fns}
        lab = {}
        for _ in range(repeat):
            for k, fn in fns.items():
                t0, c0 = time.perf_counter(), time.thread_time()
                lab[k] = fn(r)
                w[k].append(1000 * (time.perf_counter() - t0))
                c[k].append(1000 * (time.thread_time() - c0))
        for k in fns:
            wall[k].append(np.median(w[k]))
            cpu[k].append(np.median(c[k]))
            labels[k].append(lab[k])
    out = {}
    for k in fns:
        acc = float(np.mean([a == r.label for a, r in zip(labels[k], records)]))
        out[k] = {"wall_ms": float(np.median(wall[k])), "cpu_ms": float(np.median(cpu[k])), "accuracy": acc,
                  "n": len(records)}
    return out


def universal_fit(fisher: Recognizer, records, repeat: int, threads=(1, 2)) -> Dict[str, Dict]:
    """Median wall seconds of the universal GMM fit alone (what training runs) on ``records``,
    with haul on each number of ``threads`` and with a scikit-learn loop on one thread, and
    the mean log-likelihood per frame (averaged over the features) of each fitted model."""
    from sklearn.mixture import GaussianMixture
    from threadpoolctl import threadpool_limits

    samples = fisher.samples(fisher.preprocess(records), [r.label for r in records], [r.subject for r in records])
    X, lengths = pad_sequences([s.xi for s in samples])
    times, _ = pad_sequences([s.times for s in samples])
    out: Dict[str, Dict] = {}
    pts = fisher.new_encoder().universal_points(X, lengths, times)  # (N, F, D): what every fit sees
    before = torch.get_num_threads()
    for n in threads:
        torch.set_num_threads(n)
        secs = []
        for _ in range(repeat):
            enc = fisher.new_encoder()
            enc.fit_universal(X, lengths, times)
            secs.append(enc.fit_seconds_)
        g = BatchedGMM.from_parameters(enc.weights_, enc.means_, torch.diag_embed(enc.variances_), covariance_type="diag")
        out[f"haul, {n} thread{'s' * (n > 1)}"] = {"seconds": float(np.median(secs)), "threads": n,
                                                   "log_likelihood": float(g.score(pts.transpose(0, 1)).mean())}
    torch.set_num_threads(before)
    P = pts.double().numpy()  # (N, F, D), the same frames
    secs = []
    with threadpool_limits(1):
        for _ in range(repeat):
            t0 = time.perf_counter()
            models = [GaussianMixture(enc.K, covariance_type="diag", reg_covar=enc.reg_covar, tol=enc.tol,
                                      max_iter=enc.max_iter, init_params="k-means++", random_state=0).fit(P[:, f])
                      for f in range(P.shape[1])]
            secs.append(time.perf_counter() - t0)
    ll = [m.score(P[:, f]) for f, m in enumerate(models)]
    out["scikit-learn loop, 1 thread"] = {"seconds": float(np.median(secs)), "threads": 1,
                                          "log_likelihood": float(np.mean(ll))}
    return out


def stage_costs(fast: FastRecognizer, records, repeat: int) -> Dict[str, float]:
    """Wall ms per record that each stage of ``fast`` (a ``classifier=fv_nbnn`` fast path) costs
    where it runs, between the others: the median of the whole path minus the median of the path
    with that stage skipped (the SVM product done with one class's weights, the NBNN stage left
    out, the Fisher vector replaced by a fixed one), all interleaved record by record
    (:func:`timed`); ``rest`` is what no skip removes (normalisation, features, fusion).  Timed
    alone, each stage is cheaper: between the others, its data (the SVM's weights are 4 MB
    at the packaged options) must come back from the shared cache or memory."""
    import copy

    import haul.fast as hf

    r0 = records[0]
    pts = fast._linear_values(np.asarray(r0.positions), r0.skeleton, *fast._fold(r0.skeleton), points=True)
    fixed = hf._encode_points(pts, hf._uniform_times(pts.shape[-1]), fast.gmm, fast.pyramid, fast.parts,
                              fast.power, fast.intra)
    no_svm, no_nbnn = copy.copy(fast), copy.copy(fast)
    no_svm._coef = np.ascontiguousarray(fast._coef[:1])
    no_nbnn.frames = None

    def without_fv(r):
        encode, hf._encode_points = hf._encode_points, lambda *a: fixed
        try:
            return fast.predict(r.positions, r.skeleton)
        finally:
            hf._encode_points = encode

    res = timed({"whole path": lambda r: fast.predict(r.positions, r.skeleton),
                 "SVM product": lambda r: no_svm.predict(r.positions, r.skeleton),
                 "NBNN stage": lambda r: no_nbnn.predict(r.positions, r.skeleton),
                 "Fisher vector": without_fv}, records, repeat)
    whole = res.pop("whole path")["wall_ms"]
    out = {k: whole - v["wall_ms"] for k, v in res.items()}
    return {"whole path": whole, **out, "rest": whole - sum(out.values())}


def minirocket_path(reg, train_recs, length: int):
    """A fitted MiniRocket on resampled normalised positions, and its one-record predictor."""
    from aeon.classification.convolution_based import MiniRocketClassifier

    scfg = OmegaConf.create(SKELETON)

    def series(recs) -> np.ndarray:
        out = []
        for p in shared_positions(recs, reg, scfg):
            x = p.reshape(len(p), -1).T  # (48, T)
            src = np.linspace(0, x.shape[1] - 1, length)
            out.append(np.stack([np.interp(src, np.arange(x.shape[1]), row) for row in x]))
        return np.asarray(out, np.float32)

    clf = MiniRocketClassifier(random_state=0, n_jobs=1).fit(series(train_recs), np.array([r.label for r in train_recs]))
    return lambda r: str(clf.predict(series([r]))[0])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--limit", type=int, default=100, help="test recordings timed (fast, minirocket)")
    ap.add_argument("--gmm-limit", type=int, default=20, help="test recordings timed on the slow per-sample path")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--length", type=int, default=64, help="MiniRocket series length")
    ap.add_argument("--fit-repeat", type=int, default=3, help="universal GMM fits timed per setting")
    ap.add_argument("--data", default="auto", choices=["auto", "msr_action3d", "hdm05", "synthetic"],
                    help="auto: MSR Action3D when it is in $HAUL_SHARED, else the synthetic data")
    ap.add_argument("--features", default="combined_arms", help="features option of the fast paths")
    ap.add_argument("--svm-repeat", type=int, default=3, help="linear SVM fits timed per solver")
    ap.add_argument("--stages", action="store_true",
                    help="also time what each stage of the fast_nbnn path costs between the others (stage_costs)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(1)
    threadpool_limits(1)  # NumPy's BLAS on one thread too
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    reg = build_registries()
    name, tr, te = load(Path(os.environ.get("HAUL_SHARED", Path(__file__).resolve().parents[2] / "shared")), args.data)
    features = group_config("features", args.features)
    print(f"{name}: {len(tr)} training, {len(te)} test recordings; one thread")
    t0 = time.perf_counter()
    fisher, reps = train({**BASE, "features": features, "encoder": group_config("encoder", "fisher"),
                          "classifier": group_config("classifier", "linear_svm")}, reg, tr, with_reps=True)
    fast = FastRecognizer.from_recognizer(fisher)
    print(f"trained fisher in {time.perf_counter() - t0:.1f} s (universal GMM fit {fisher.encoder_.fit_seconds_:.2f} s wall, "
          f"{fisher.encoder_.fit_cpu_seconds_:.2f} s CPU)")
    # before MiniRocket and the GMM path are built: nothing else of this process runs beside it
    fits = universal_fit(fisher, tr, args.fit_repeat)
    print(f"universal GMM fit alone on all {len(tr)} training recordings (median of {args.fit_repeat}):")
    ref = fits["haul, 1 thread"]["seconds"]
    for k, v in fits.items():
        print(f"  {k:28s} {v['seconds']:7.2f} s  {v['seconds'] / ref:5.2f}x  log-likelihood per frame {v['log_likelihood']:.4f}")
    test_reps = fisher.represent(fisher.samples(fisher.preprocess(te), [r.label for r in te], [r.subject for r in te]))
    svms = svm_fit(reps, [r.label for r in tr], test_reps, args.svm_repeat)
    print(f"linear SVM fit on the {reps.shape[0]} x {reps.shape[1]} training Fisher vectors (median of {args.svm_repeat}):")
    ref = svms["haul, Gram-matrix Newton"]["seconds"]
    for k, v in svms.items():
        print(f"  {k:28s} {v['seconds']:7.2f} s  {v['seconds'] / ref:6.1f}x  primal objective {v['primal']:.6f}")
    print(f"  the two label {100 * v['same_test_labels']:.1f} % of the {len(te)} test recordings alike")
    spread = lambda n: te[::max(1, len(te) // n)][:n]  # noqa: E731  (every class, not the first few)
    fused = FastRecognizer.from_recognizer(train({**BASE, "features": features,
                                                  "encoder": group_config("encoder", "fisher"),
                                                  "classifier": group_config("classifier", "fv_nbnn")}, reg, tr))
    unfolded = FastRecognizer.from_recognizer(fisher)
    unfolded._fold = lambda skeleton: None  # the app's normalisation and extractor, then the same encoding
    paths = {"fast": lambda r: fast.predict(r.positions, r.skeleton),
             "fast_unfolded": lambda r: unfolded.predict(r.positions, r.skeleton),
             "fast_nbnn": lambda r: fused.predict(r.positions, r.skeleton)}
    try:
        paths["minirocket"] = minirocket_path(reg, tr, args.length)
    except ImportError:
        print("minirocket: aeon is not installed (pip install 'haul[bench]'); skipped")
    recs = spread(args.limit)  # the records every fast path and MiniRocket are timed on
    res = timed(paths, recs, args.repeat)  # fast and MiniRocket interleaved, record by record
    t0 = time.perf_counter()
    gmm = train({**BASE, "encoder": group_config("encoder", "gmm"), "classifier": group_config("classifier", "svm")},
                reg, tr)
    print(f"trained the per-sample GMM path in {time.perf_counter() - t0:.1f} s")
    res.update(timed({"gmm": lambda r: gmm.predict_records([r])[0]}, spread(args.gmm_limit), 1))
    print(f"\n{'path':12s} {'wall ms':>9s} {'cpu ms':>8s} {'accuracy':>9s} {'n':>4s}  ratio to fast (wall, cpu)")
    for k, v in res.items():
        print(f"{k:12s} {v['wall_ms']:9.2f} {v['cpu_ms']:8.2f} {100 * v['accuracy']:8.1f}% {v['n']:4d}  "
              f"{v['wall_ms'] / res['fast']['wall_ms']:.2f}x, {v['cpu_ms'] / res['fast']['cpu_ms']:.2f}x")
    stages = None
    if args.stages:
        stages = stage_costs(fused, recs, args.repeat)
        print(f"\nfast_nbnn, what each stage costs between the others (wall ms per record, {len(recs)} records):")
        for k, v in stages.items():
            print(f"  {k:14s} {v:6.2f} ms  {100 * v / stages['whole path']:5.1f} %")
    if args.json:
        Path(args.json).write_text(json.dumps({"dataset": name, "results": res, "universal_fit": fits,
                                                "svm_fit": svms, "stages": stages}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
