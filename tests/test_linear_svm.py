"""classifier=linear_svm: the Gram-matrix Newton solver solves LinearSVC's problem."""
import numpy as np
import pytest
from sklearn.svm import LinearSVC

from haul.classifiers import linear
from haul.classifiers.linear import LinearSVMClassifier, ovr_targets, squared_hinge_ovr, squared_hinge_primal


def _data(n_classes, n=60, d=400, seed=0):
    g = np.random.default_rng(seed)
    y = np.repeat(np.arange(n_classes), n // n_classes).astype(str)
    centres = g.normal(size=(n_classes, d)) * 0.15
    X = centres[y.astype(int)] + g.normal(size=(len(y), d)) * 0.1
    return X / np.linalg.norm(X, axis=1, keepdims=True), y


@pytest.mark.parametrize("n_classes,C", [(2, 10.0), (4, 10.0), (5, 0.1)])
def test_gram_solver_reaches_liblinears_optimum(n_classes, C):
    X, y = _data(n_classes)
    X[:, 0] += np.random.default_rng(1).normal(size=len(X))  # overlapping classes: margins violated
    ours = LinearSVMClassifier(C=C).fit(X, y)
    ref = LinearSVC(C=C, max_iter=100000, tol=1e-8, random_state=0).fit(X, y)
    ours_coef = ours.coef_[1:] if n_classes == 2 else ours.coef_  # two classes: [-w, w] kept
    ours_b = ours.intercept_[1:] if n_classes == 2 else ours.intercept_
    assert np.allclose(ours_coef, ref.coef_, atol=1e-4 * np.abs(ref.coef_).max())
    assert np.allclose(ours_b, ref.intercept_, atol=1e-4 * max(np.abs(ref.intercept_).max(), 1e-3))
    p_ours = squared_hinge_primal(ours.coef_, ours.intercept_, ours.classes_, X, y, C)
    p_ref = squared_hinge_primal(ref.coef_, ref.intercept_, ref.classes_, X, y, C)
    assert p_ours <= p_ref * (1 + 1e-9)
    # the objective of the problems as posed: ½|w|² + C Σ slack², written out for the first one
    pos, Y = ovr_targets(y, ref.classes_)
    w, b = ref.coef_[0], ref.intercept_[0]
    one = 0.5 * (w @ w + b * b) + C * (np.maximum(0.0, 1.0 - Y[:, 0] * (X @ w + b)) ** 2).sum()
    assert one <= p_ref and (len(pos) > 1 or one == pytest.approx(p_ref))
    assert list(ours.classes_) == list(ref.classes_)
    assert (ours.predict(X) == ref.predict(X)).all()


def test_optimality_condition_holds():
    X, y = _data(3, seed=2)
    K = X @ X.T + 1.0
    _, Y = ovr_targets(y, np.unique(y))
    beta, n_iter, ok = squared_hinge_ovr(K, Y, 3.0)
    assert ok and n_iter.shape == (3,) and (n_iter >= 1).all()
    slack = np.maximum(0.0, 1.0 - Y * (K @ beta))
    assert np.allclose(beta, 2 * 3.0 * Y * slack, atol=1e-9)
    assert (beta * Y >= -1e-12).all()  # the dual variables y ⊙ β are non-negative
    assert (slack > 0).any() and (slack == 0).any()  # some samples inside the margin, some outside


def test_more_samples_than_dimensions_uses_liblinear(monkeypatch):
    X, y = _data(3, n=90, d=20, seed=3)
    called = []
    monkeypatch.setattr(linear, "squared_hinge_ovr", lambda *a, **k: called.append(1))
    clf = LinearSVMClassifier(C=1.0).fit(X, y)
    assert not called and clf.coef_.shape == (3, 20)
    ref = LinearSVC(C=1.0, max_iter=5000, random_state=0).fit(X, y)
    assert (clf.predict(X) == ref.predict(X)).all()


def test_no_convergence_falls_back_to_liblinear(monkeypatch):
    X, y = _data(3, seed=4)
    monkeypatch.setattr(linear, "squared_hinge_ovr", lambda K, Y, C, **k: (np.zeros(Y.shape), np.full(Y.shape[1], 100), False))
    clf = LinearSVMClassifier(C=1.0).fit(X, y)
    ref = LinearSVC(C=1.0, max_iter=5000, random_state=0).fit(X, y)
    assert np.allclose(clf.coef_, ref.coef_)


def test_one_class_is_refused():
    X, _ = _data(2)
    with pytest.raises(ValueError, match="at least 2 classes"):
        LinearSVMClassifier().fit(X, np.array(["a"] * len(X)))
