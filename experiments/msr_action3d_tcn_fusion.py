"""MSR Action3D: does a small temporal convolutional network on the Fisher encoder's frame points
add anything to ``classifier=fv_nbnn``?  Leave-one-subject-out on the training subjects 1, 3, 5,
7, 9 only (``--test``: the test subjects, for a row already chosen).

* Input: the per-frame points of :func:`msr_action3d_nbnn_fusion.frame_source` (``ξ``, velocity,
  acceleration of the 30 ``combined_arms`` features, 270 values), standardised on the training
  frames, resampled to ``T`` frames (linear, :func:`haul.align.dtw.resample`).
* Net: ``layers`` dilated 1-D convolutions (``width`` channels, kernel 5, dilation 1, 2, 4, ...),
  batch norm, ReLU, dropout, mean + max pooling over time, a linear layer to the 20 classes.
* Training: AdamW, ``epochs``, one-cycle learning rate, random temporal crops (``crop``: the
  smallest kept fraction of the frames) and Gaussian noise; ``seeds`` nets averaged.
* Fusion: the SVM scores minus ``beta`` times the NBNN distances (the packaged fv_nbnn, standardised
  per sequence) plus ``gamma`` times the net's standardised log-probabilities.

Measured 2026-12-23 (pooled LOSO accuracy over the 291 training instances; columns ``gamma``
0 / 0.1 / 0.2 / 0.3 / 0.5 / 1.0 / the net alone; rows: ``beta`` 0, the SVM and the net, and
``beta`` 0.3, the packaged fv_nbnn and the net), with whole-frame crops and
:func:`haul.align.dtw.resample`:

    {"epochs": 60}                                  beta 0:   90.7 / 92.4 / 91.8 / 91.4 / 91.4 / 90.7 / 86.3
                                                    beta 0.3: 94.2 / 92.8 / 93.5 / 92.8 / 92.1 / 92.4
    {"epochs": 100, "seeds": 3, "dropout": 0.5}     beta 0:   90.7 / 92.1 / 90.0 / 90.0 / 90.7 / 89.0 / 84.9
                                                    beta 0.3: 94.2 / 92.8 / 91.8 / 91.4 / 91.8 / 91.4

(The first version cropped at fractional frames with its own interpolation: the net alone 83.2 /
82.8 %, fused with fv_nbnn 92.8 % at most.)  The net alone is near NBNN alone (85-86 %), and
with the SVM alone it gains up to 5 instances; but with fv_nbnn any weight on it loses.  Not
adopted; the test subjects were not read.

Usage::

    /work/bin/hpy experiments/msr_action3d_tcn_fusion.py '{}' '{"width": 128}'
"""
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import numpy as np  # noqa: E402
import torch  # noqa: E402

import msr_action3d_nbnn_fusion as F  # noqa: E402
from haul.align.dtw import resample  # noqa: E402

F.LSVC = True  # the app's classifier=linear_svm on the Fisher vectors, as the packaged fv_nbnn
E, GAMMAS = F.E, F.GAMMAS
DEFAULTS = dict(T=32, width=64, layers=3, dropout=0.3, epochs=120, lr=3e-3, wd=1e-3, crop=0.8,
                noise=0.1, seeds=1, batch=32, beta=0.3)


class Net(torch.nn.Module):
    def __init__(self, m: int, c: int, o: dict):
        super().__init__()
        layers, d = [], m
        for k in range(o["layers"]):
            layers += [torch.nn.Conv1d(d, o["width"], 5, padding=2 * 2 ** k, dilation=2 ** k),
                       torch.nn.BatchNorm1d(o["width"]), torch.nn.ReLU(), torch.nn.Dropout(o["dropout"])]
            d = o["width"]
        self.body = torch.nn.Sequential(*layers)
        self.head = torch.nn.Linear(2 * d, c)

    def forward(self, x):  # x (B, M, T)
        h = self.body(x)
        return self.head(torch.cat([h.mean(2), h.amax(2)], 1))


def net_scores(o: dict, tr: np.ndarray, te: np.ndarray, classes: np.ndarray) -> np.ndarray:
    """Log-probabilities (len(te), C) of the averaged nets trained on ``tr``."""
    pts = {i: F.frame_source(int(i), "points") for i in np.concatenate([tr, te])}
    allf = np.concatenate([pts[i] for i in tr])
    mu, sd = allf.mean(0), allf.std(0) + 1e-6
    z = {i: torch.as_tensor((p - mu) / sd, dtype=torch.float32) for i, p in pts.items()}
    y = torch.as_tensor(np.searchsorted(classes, E.L[tr].astype(str)))
    Xte = resample([z[i] for i in te], o["T"]).transpose(1, 2)  # (n, M, T)
    out = 0.0
    for seed in range(o["seeds"]):
        g = np.random.default_rng(seed)
        torch.manual_seed(seed)
        net = Net(allf.shape[1], len(classes), o)
        opt = torch.optim.AdamW(net.parameters(), lr=o["lr"], weight_decay=o["wd"])
        sched = torch.optim.lr_scheduler.OneCycleLR(opt, o["lr"], total_steps=o["epochs"] * -(-len(tr) // o["batch"]))
        for ep in range(o["epochs"]):
            net.train()
            perm = g.permutation(len(tr))
            for s in range(0, len(tr), o["batch"]):
                idx = perm[s:s + o["batch"]]
                crops = []  # a random crop of at least ``crop`` of every sequence (3 frames at least)
                for j in idx:
                    x = z[tr[j]]
                    n = max(min(len(x), 3), int(round(g.uniform(o["crop"], 1.0) * len(x))))
                    a = int(g.integers(0, len(x) - n + 1))
                    crops.append(x[a:a + n])
                xb = resample(crops, o["T"]).transpose(1, 2)
                xb = xb + o["noise"] * torch.randn_like(xb)
                loss = torch.nn.functional.cross_entropy(net(xb), y[idx])
                opt.zero_grad()
                loss.backward()
                opt.step()
                sched.step()
        net.eval()
        with torch.no_grad():
            out = out + torch.log_softmax(net(Xte), 1).numpy()
    return out / o["seeds"]


def run(o: dict, test: bool = False):
    """``{(beta, gamma): percent correct}`` of the net fused with the SVM (beta 0) and with the
    packaged fv_nbnn (beta ``o["beta"]``)."""
    third = lambda tr, te, cls: [net_scores(o, tr, te, np.asarray(cls))]  # noqa: E731
    return F.third_score_loso(third, betas=(0.0, o["beta"]), test=test)[0]


if __name__ == "__main__":
    torch.set_num_threads(int(os.environ.get("THREADS", "2")))
    test = "--test" in sys.argv[1:]
    for arg in [a for a in sys.argv[1:] if a != "--test"] or ["{}"]:
        o = {**DEFAULTS, **json.loads(arg)}
        t0 = time.time()
        r = run(o, test)
        rows = []
        for beta in sorted({b for b, _ in r}):
            rows.append(f"beta {beta}: " + " ".join(f"{'alone' if g > 100 else g}:{r[(beta, g)]:.1f}" for g in GAMMAS))
        print(("test subjects: " if test else "") + arg, " | ".join(rows), f"[{time.time() - t0:.0f}s]", flush=True)
