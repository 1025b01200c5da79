"""``task=run``: the main job, extended by every stage that exists.

Stages: load + summary, protocol folds, preprocessing (shared skeleton, normalisation,
features), samples per mode, encoding, classification, evaluation, model file.
"""
from __future__ import annotations

import time
from typing import List, Tuple

import numpy as np

from haul.data.dataset import Dataset, split
from haul.errors import ConfigError
from haul.features.limb_diff import LimbDifference
from haul.model_io import save_model
from haul.plots import confusion_png
from haul.preprocess import features_of, shared_positions
from haul.recognition import Recognizer, scores
from haul.tasks.imitate import learn_and_generate
from haul.tasks.context import RunContext
from haul.tasks.summary import load_and_summarise

PROTOCOLS = ("split", "loso")
#: metrics.json "test_grouping" per mode: how test instances are put into samples.
TEST_GROUPING = {"individual": "none (each test instance alone)", "batch": "true subject and class (paper protocol)"}


def folds(ds: Dataset, dcfg) -> List[Tuple[str, List[str], List[str]]]:
    """(name, train subjects, test subjects) per fold of ``dataset.protocol``."""
    if dcfg.protocol == "split":
        train, test = split(ds, dcfg)
        return [("split", train.subjects, test.subjects)]
    if dcfg.protocol == "loso":
        listed = set(map(str, (dcfg.train_subjects or []))) | set(map(str, (dcfg.test_subjects or [])))
        subjects = [s for s in ds.subjects if not listed or s in listed]
        if len(subjects) < 2:
            raise ConfigError("dataset.protocol", f"loso needs at least 2 subjects, found {subjects}")
        return [(s, [x for x in subjects if x != s], [s]) for s in subjects]
    raise ConfigError("dataset.protocol", f"got {dcfg.protocol!r}; expected one of {', '.join(PROTOCOLS)}")


def classify_ms(rec: Recognizer, records, limit: int = 40) -> float:
    """Median milliseconds from a raw sequence to its label, one sequence at a time."""
    from haul.fast import record_predictor

    predict, times = record_predictor(rec), []  # the fast path of encoder=fisher when there is one
    for r in records[:limit]:
        t0 = time.perf_counter()
        predict(r)
        times.append(1000.0 * (time.perf_counter() - t0))
    return float(np.median(times)) if times else float("nan")


def bic_per_k(rec: Recognizer, samples, ks) -> dict:
    """Mean BIC of the per-(sample, feature) GMMs over (t, ξ) for each K (lower is better)."""
    from haul.align.dtw import pad_sequences
    from haul.encoders.base import sequence_points
    from haul.encoders.gmm import select_k_bic

    X, lengths = pad_sequences([s.xi for s in samples])
    times, _ = pad_sequences([s.times for s in samples])
    P, mask, _ = sequence_points(X, lengths, times)
    e = rec.cfg.encoder
    return select_k_bic(P, mask, ks, reg_covar=float(e.get("reg_covar", 1e-4)), random_state=int(rec.cfg.seed))


def run(ctx: RunContext) -> None:
    cfg = ctx.cfg
    ds = load_and_summarise(ctx)
    fold_list = folds(ds, cfg.dataset)
    train_subj = sorted({s for _, tr, _ in fold_list for s in tr})
    test_subj = sorted({s for _, _, te in fold_list for s in te})
    # for loso every subject is both trained on and tested (in different folds)
    n_train = sum(r.subject in set(train_subj) for r in ds.records)
    n_test = sum(r.subject in set(test_subj) for r in ds.records)
    ctx.metrics.update({
        "dataset": ds.name, "mode": cfg.mode.name, "protocol": cfg.dataset.protocol, "classes": ds.classes,
        "counts": {"total": len(ds), "train": n_train, "test": n_test},
        "subjects": {"train": fold_list[0][1], "test": fold_list[0][2]} if len(fold_list) == 1
        else {"folds": [f for f, _, _ in fold_list]},
    })
    rec = Recognizer(cfg, ctx.registries)
    with ctx.timer("preprocess"):
        pos = shared_positions(ds.records, ctx.registries, cfg.skeleton)
        xi = features_of(rec.extractor, pos)
    ctx.metrics["features"] = {"name": cfg.features.name, "n_features": int(xi[0].shape[1]) if xi else 0,
                               "names": list(getattr(rec.extractor, "names", []))}
    if len(ds.classes) < 2:
        ctx.echo(f"{ds.name}: {len(ds)} instances of {len(ds.classes)} class(es); action-label learning needs 2 or more")
    else:
        learn_labels(ctx, ds, rec, xi, fold_list, train_subj, test_subj)
    if cfg.trajectory.enabled and ds.records:
        ext = rec.extractor
        if not isinstance(ext, LimbDifference):  # trajectories are generated in the paper's ξ space
            ext = LimbDifference(device=cfg.device)
            with ctx.timer("preprocess"):
                xi = features_of(ext, pos)
        learn_and_generate(ctx, ds, xi, pos, ext.names, [list(p) for p in ext.pairs])


def learn_labels(ctx: RunContext, ds, rec: Recognizer, xi, fold_list, train_subj, test_subj) -> None:
    """Samples per mode, representations, SVM per fold, evaluation, confusion PNG, model.pt."""
    cfg = ctx.cfg
    labels = [r.label for r in ds.records]
    subjects = [r.subject for r in ds.records]
    with ctx.timer("samples"):
        samples = rec.samples(xi, labels, subjects)
    s_subj = np.array([s.subject for s in samples])
    with ctx.timer("encode"):  # a universal encoder (fisher) is fitted per fold on its training samples
        reps = rec.represent(samples, keep=True, fit_on=np.flatnonzero(np.isin(s_subj, fold_list[0][1])) if rec.universal else None)
    ctx.metrics["representation"] = {"encoder": cfg.encoder.name, "K": int(cfg.encoder.K), "length": int(reps.shape[1]),
                                     "samples": len(samples)}
    ctx.metrics["test_grouping"] = TEST_GROUPING.get(str(cfg.mode.name), str(cfg.mode.name))
    ctx.log.info("representation: %d samples x %d values", *reps.shape)
    if cfg.task.get("bic_ks"):
        with ctx.timer("bic"):
            ctx.metrics["bic"] = bic_per_k(rec, samples, list(cfg.task.bic_ks))
        ctx.echo("mean BIC per K: " + ", ".join(f"K={k}: {v:.1f}" for k, v in ctx.metrics["bic"].items()))
    s_labels = [s.label for s in samples]
    truth, pred, per_fold = [], [], []
    with ctx.timer("classify"):
        for name, tr, te in fold_list:
            itr, ite = np.flatnonzero(np.isin(s_subj, tr)), np.flatnonzero(np.isin(s_subj, te))
            if len(ite) == 0:
                continue
            if rec.universal and name != fold_list[0][0]:
                reps = rec.represent(samples, keep=True, fit_on=itr)
            rec.fit(reps[itr], [s_labels[i] for i in itr], s_subj[itr].tolist())
            p = rec.predict_reps(reps[ite])
            t = [s_labels[i] for i in ite]
            truth += t
            pred += p
            per_fold.append({"fold": name, "test_subjects": list(te), "n_test": len(ite),
                             "accuracy": float(np.mean(np.array(p) == np.array(t)))})
    # the saved model is trained on every training sample of the protocol: for split that is the
    # one fold's classifier; for loso (or a split without test data) it is fitted here
    itrain = np.flatnonzero(np.isin(s_subj, train_subj if cfg.dataset.protocol == "loso" else fold_list[0][1]))
    if cfg.dataset.protocol == "loso" or not per_fold:
        with ctx.timer("fit_final"):
            if rec.universal:
                reps = rec.represent(samples, keep=True, fit_on=itrain)
            rec.fit(reps[itrain], [s_labels[i] for i in itrain], s_subj[itrain].tolist())
    save_model(ctx.outputs.path("model.pt"), rec.payload())
    if not truth:
        ctx.echo(f"{ds.name}: no test instance (test subjects {test_subj} absent); trained on {len(itrain)} samples. "
                 "Use dataset.protocol=loso or set dataset.test_subjects")
        return
    result = scores(truth, pred, ds.classes)
    test_records = [r for r in ds.records if r.subject in set(fold_list[-1][2])]
    with ctx.timer("classify_timing"):
        ms = classify_ms(rec, test_records)
    ctx.metrics.update(result)
    ctx.metrics.update({"folds": per_fold, "classify_ms_per_activity": ms,
                        "test_instances": len(truth), "train_samples": int(len(itrain))})
    confusion_png(np.array(result["confusion"]), ds.classes, ctx.outputs.path("confusion.png"),
                  title=f"{ds.name} {cfg.mode.name} K={cfg.encoder.K}: accuracy {100 * result['accuracy']:.2f}%")
    folds_txt = "" if len(per_fold) == 1 else " (" + ", ".join(f"{f['fold']}: {100 * f['accuracy']:.1f}%" for f in per_fold) + ")"
    ctx.echo(f"{ds.name} [{cfg.dataset.protocol}, {cfg.mode.name}, {cfg.encoder.name} K={cfg.encoder.K}]: "
             f"accuracy {100 * result['accuracy']:.2f}% on {len(truth)} test samples{folds_txt}; "
             f"{ms:.1f} ms per activity")
