"""Stage ``labels``: action-label learning and its evaluation (paper Sections III-B/C).

Inputs: ``state.dataset``, ``state.xi``; ``cfg.mode``, ``cfg.aligner``, ``cfg.encoder``,
``cfg.classifier``, ``cfg.dataset.protocol``, ``cfg.task.bic_ks``.
Outputs: ``state.recognizer`` (fitted on the protocol's training samples); ``model.pt``,
``confusion.png``; metrics ``mode``, ``protocol``, ``counts``, ``subjects``, ``representation``,
``accuracy``, ``per_class_accuracy``, ``confusion``, ``folds``, ``classify_ms_per_activity``, ...
"""
from __future__ import annotations

import time
from typing import List, Tuple

import numpy as np

from haul.data.dataset import Dataset, split
from haul.data.record import median_fps
from haul.errors import ConfigError
from haul.model_io import save_model
from haul.pipeline.state import State
from haul.plots import confusion_png
from haul.progress import busy, progress
from haul.recognition import Recognizer, scores
from haul.validate import check_encoder_fits, check_training_classes

REQUIRES = ("dataset", "xi")
PROVIDES = ("recognizer",)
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


def check_folds(ds: Dataset, dcfg) -> None:
    """Refuse a protocol whose folds cannot train a classifier (fewer than 2 classes in a training set).

    Called by stage ``load`` as soon as the records are known, so such a run stops before any work.
    """
    labels, subjects = np.array([r.label for r in ds.records]), np.array([r.subject for r in ds.records])
    if len(set(labels.tolist())) < 2:
        return  # one class in the whole dataset: stage labels says so and skips action labels
    fold_list = folds(ds, dcfg)
    for name, tr, te in fold_list:
        if np.isin(subjects, te).any():
            check_training_classes(labels[np.isin(subjects, tr)].tolist(), name, tr)
    final = sorted({s for _, tr, _ in fold_list for s in tr}) if dcfg.protocol == "loso" else fold_list[0][1]
    check_training_classes(labels[np.isin(subjects, final)].tolist(), "final", final)  # the saved model's


def classify_ms(rec: Recognizer, records, limit: int = 40) -> float:
    """Median milliseconds from a raw sequence to its label, one sequence at a time; the fast path
    runs on one thread (small products: more threads only add waiting)."""
    from contextlib import nullcontext

    from threadpoolctl import threadpool_limits

    from haul.fast import has_fast_path, record_predictor

    predict, times = record_predictor(rec), []  # the fast path of encoder=fisher when there is one
    # entered once: per record, finding the thread pools would cost more than the prediction
    with threadpool_limits(1) if has_fast_path(rec) else nullcontext():
        for r in records[:limit]:
            t0 = time.perf_counter()
            predict(r)
            times.append(1000.0 * (time.perf_counter() - t0))
    return float(np.median(times)) if times else float("nan")


def bic_per_k(rec: Recognizer, samples, ks) -> dict:
    """Mean BIC of the per-(sample, feature) GMMs over (t, ξ) for each K (lower is better)."""
    from haul.encoders.base import sequence_points
    from haul.encoders.gmm import select_k_bic
    from haul.sequences import pad_sequences

    X, lengths = pad_sequences([s.xi for s in samples])
    times, _ = pad_sequences([s.times for s in samples])
    P, mask, _ = sequence_points(X, lengths, times)
    e = rec.cfg.encoder
    return select_k_bic(P, mask, ks, reg_covar=float(e.get("reg_covar", 1e-4)), random_state=int(rec.cfg.seed))


def run(ctx, state: State) -> None:
    cfg, ds = ctx.cfg, state.dataset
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
    from haul.estimators.recognizer import ActionRecognizer  # scikit-learn's base, on first use

    state.recognizer = ActionRecognizer.from_config(cfg).make_recognizer()
    state.recognizer.fps_ = median_fps(ds.records)  # one source, one rate: what a stream is resampled to
    if len(ds.classes) < 2:
        ctx.echo(f"{ds.name}: {len(ds)} instances of {len(ds.classes)} class(es); action-label learning needs 2 or more")
        return
    learn_labels(ctx, ds, state.recognizer, state.xi, fold_list, train_subj, test_subj)


def _encode(ctx, ds, rec: Recognizer, xi, fold_list):
    """Samples per mode and their representation vectors (``metrics.representation``, ``bic``).

    A universal encoder (``encoder=fisher``) is fitted on the first fold's training samples only.
    """
    cfg = ctx.cfg
    with ctx.timer("samples"):
        samples = rec.samples(xi, [r.label for r in ds.records], [r.subject for r in ds.records])
    check_encoder_fits(cfg, samples)
    s_subj = np.array([s.subject for s in samples])
    fit_on = np.flatnonzero(np.isin(s_subj, fold_list[0][1])) if rec.universal else None
    with ctx.timer("encode"), busy(ctx, "encode (EM)"):
        reps = rec.represent(samples, keep=True, fit_on=fit_on)
    ctx.metrics["encoder_diagnostics"] = getattr(rec.encoder_, "diagnostics_", None)  # EM convergence/fallbacks
    ctx.metrics["representation"] = {"encoder": cfg.encoder.name, "K": int(cfg.encoder.K), "length": int(reps.shape[1]),
                                     "samples": len(samples)}
    ctx.metrics["test_grouping"] = TEST_GROUPING.get(str(cfg.mode.name), str(cfg.mode.name))
    ctx.log.info("representation: %d samples x %d values", *reps.shape)
    if cfg.task.get("bic_ks"):
        with ctx.timer("bic"), busy(ctx, "BIC per K"):
            ctx.metrics["bic"] = bic_per_k(rec, samples, list(cfg.task.bic_ks))
        ctx.echo("mean BIC per K: " + ", ".join(f"K={k}: {v:.1f}" for k, v in ctx.metrics["bic"].items()))
    return samples, reps


def _evaluate_folds(ctx, rec: Recognizer, samples, reps, s_labels, s_subj, fold_list):
    """Fit on each fold's training samples and label its test samples (a universal encoder is
    refitted on every later fold's training samples, so no fold sees its test subjects)."""
    truth, pred, per_fold = [], [], []
    with ctx.timer("classify"):
        for name, tr, te in progress(fold_list, "folds", ctx, unit="fold"):
            itr, ite = np.flatnonzero(np.isin(s_subj, tr)), np.flatnonzero(np.isin(s_subj, te))
            if len(ite) == 0:
                continue
            check_training_classes([s_labels[i] for i in itr], name, tr)
            if rec.universal and name != fold_list[0][0]:
                reps = rec.represent(samples, keep=True, fit_on=itr)
            rec.fit(reps[itr], [s_labels[i] for i in itr], s_subj[itr].tolist(), [samples[i] for i in itr])
            p = rec.predict_reps(reps[ite], [samples[i] for i in ite])
            t = [s_labels[i] for i in ite]
            truth += t
            pred += p
            per_fold.append({"fold": name, "test_subjects": list(te), "n_test": len(ite),
                             "accuracy": float(np.mean(np.array(p) == np.array(t)))})
    return truth, pred, per_fold


def learn_labels(ctx, ds, rec: Recognizer, xi, fold_list, train_subj, test_subj) -> None:
    """Samples per mode, representations, SVM per fold, evaluation, confusion PNG, model.pt."""
    cfg = ctx.cfg
    samples, reps = _encode(ctx, ds, rec, xi, fold_list)
    s_labels = [s.label for s in samples]
    s_subj = np.array([s.subject for s in samples])
    truth, pred, per_fold = _evaluate_folds(ctx, rec, samples, reps, s_labels, s_subj, fold_list)
    # the saved model is trained on every training sample of the protocol: for split that is the
    # one fold's classifier; for loso (or a split without test data) it is fitted here
    itrain = np.flatnonzero(np.isin(s_subj, train_subj if cfg.dataset.protocol == "loso" else fold_list[0][1]))
    if cfg.dataset.protocol == "loso" or not per_fold:
        check_training_classes([s_labels[i] for i in itrain], "final", train_subj)
        with ctx.timer("fit_final"), busy(ctx, "final fit"):
            if rec.universal:
                reps = rec.represent(samples, keep=True, fit_on=itrain)
            rec.fit(reps[itrain], [s_labels[i] for i in itrain], s_subj[itrain].tolist(), [samples[i] for i in itrain])
    save_model(ctx.outputs.path("model.pt"), rec.payload(), dataset=cfg.dataset,
               skeleton=ds.records[0].skeleton if ds.records else None)
    if not truth:
        ctx.echo(f"{ds.name}: no test instance (test subjects {test_subj} absent); trained on {len(itrain)} samples. "
                 "Use dataset.protocol=loso or set dataset.test_subjects")
        return
    result = scores(truth, pred, ds.classes)
    test_records = [r for r in ds.records if r.subject in set(fold_list[-1][2])]
    with ctx.timer("classify_timing"), busy(ctx, "timing single-sequence classification"):
        ms = classify_ms(rec, test_records)
    ctx.metrics.update(result)
    ctx.metrics.update({"folds": per_fold, "classify_ms_per_activity": ms,
                        "test_instances": len(truth), "train_samples": int(len(itrain)),
                        "train_window_samples": int(rec.n_window_samples_),
                        "train_transition_samples": int(rec.n_transition_samples_)})
    _report(ctx, ds, result, per_fold, len(truth), ms)


def _report(ctx, ds, result, per_fold, n_test: int, ms: float) -> None:
    """``confusion.png`` and the console line."""
    cfg = ctx.cfg
    confusion_png(np.array(result["confusion"]), ds.classes, ctx.outputs.path("confusion.png"),
                  title=f"{ds.name} {cfg.mode.name} K={cfg.encoder.K}: accuracy {100 * result['accuracy']:.2f}%")
    folds_txt = "" if len(per_fold) == 1 else " (" + ", ".join(f"{f['fold']}: {100 * f['accuracy']:.1f}%" for f in per_fold) + ")"
    ctx.echo(f"{ds.name} [{cfg.dataset.protocol}, {cfg.mode.name}, {cfg.encoder.name} K={cfg.encoder.K}]: "
             f"accuracy {100 * result['accuracy']:.2f}% on {n_test} test samples{folds_txt}; "
             f"{ms:.1f} ms per activity")
