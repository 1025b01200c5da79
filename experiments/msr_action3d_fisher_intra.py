"""MSR Action3D, encoder=fisher: LOSO over the training subjects 1,3,5,7,9 of the normalisation variants
(pyramid [1,2,3] or [1,2,3,4], with or without intra-normalisation) from one universal fit per fold.

Classifier: one-vs-rest hinge SVMs on the precomputed linear kernel (a fast stand-in for
classifier=linear_svm, whose LinearSVC takes minutes per fit on these 65k-dim vectors here).

Usage: /work/bin/hpy experiments/msr_action3d_fisher_intra.py [K] [velocity]
"""
import sys, time, json, numpy as np, torch
import os; sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import msr_action3d_fisher_cv as M
from haul.align.dtw import pad_sequences
from haul.encoders.fisher import FisherEncoder, normalise_fv
torch.set_num_threads(1)
xi, L, S = M.features("/work/shared/data/msr-action3d", "/tmp/haul_msr_action3d_combined.npz")
K = int(sys.argv[1]) if len(sys.argv) > 1 else 16
vel = float(sys.argv[2]) if len(sys.argv) > 2 else 10.0
PYR = (1, 2, 3, 4)
idx = np.flatnonzero(np.isin(S, M.TRAIN))
variants = {"p123": (list(range(6)), False), "p123i": (list(range(6)), True),
            "p1234": (list(range(10)), False), "p1234i": (list(range(10)), True)}
Cs = (1.0, 10.0, 100.0)
from sklearn.svm import SVC
def ovr_kernel(Xtr, ytr, Xte, C):
    """One-vs-rest hinge-loss SVMs on the linear kernel (a fast proxy of LinearSVC for n << d)."""
    Ktr, Kte = Xtr @ Xtr.T, Xte @ Xtr.T
    cls = np.unique(ytr)
    sc = np.stack([SVC(kernel="precomputed", C=C).fit(Ktr, ytr == c).decision_function(Kte) for c in cls], 1)
    return cls[sc.argmax(1)]
correct = {(v, C): 0 for v in variants for C in Cs}
t0 = time.time()
for s in M.TRAIN:
    itr, ite = idx[S[idx] != s], idx[S[idx] == s]
    enc = FisherEncoder(K, random_state=0, velocity=vel, pyramid=PYR)
    X, l = pad_sequences([xi[i] for i in itr]); enc.fit_universal(X, l)
    X, l = pad_sequences([xi[i] for i in idx])
    st = []
    for a in range(0, len(idx), 16):
        Xa = X[a:a+16, :int(l[a:a+16].max())]
        st.append(enc._stats(Xa, l[a:a+16], None, ("means", "variances")))
    st = torch.cat(st)
    pos = {i: k for k, i in enumerate(idx)}
    for v, (cells, intra) in variants.items():
        if intra == "p1":
            R = normalise_fv(st[:, cells], 0.3, True).double().numpy()
        else:
            R = normalise_fv(st[:, cells], 0.5, intra).double().numpy()
        a_tr = [pos[i] for i in itr]; a_te = [pos[i] for i in ite]
        for C in Cs:
            p = ovr_kernel(R[a_tr], L[itr], R[a_te], C)
            correct[(v, C)] += int((p == L[ite]).sum())
    print(s, f"{time.time()-t0:.0f}s", {v: correct[(v, 10.0)] for v in variants}, flush=True)
for v in variants:
    print(v, " ".join(f"C={C:g}: {100*correct[(v,C)]/len(idx):.1f}" for C in Cs))
