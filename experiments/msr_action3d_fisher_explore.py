"""MSR Action3D, ``encoder=fisher``: leave-one-subject-out exploration of what else the Fisher
vectors could use, on the training subjects 1, 3, 5, 7, 9 only (the test subjects are not read
for any row; ``--test`` reports one chosen row on them).

Each row is a JSON object of changes from the base (the packaged ``encoder=fisher`` before
acceleration: K=16, velocity 10, pyramid 1/2/3, means + variances, power 0.5, intra, on the
34 ``features=combined`` vectors).  Keys:

* ``acc``: acceleration scale; ``vel``: velocity scale; ``K``; ``power``; ``sigma``: Gaussian
  smoothing of ξ (frames); ``ctx`` / ``ctx_scale``: offsets ``x[t+o] - x[t]`` as extra point values;
* ``drop``: feature blocks left out (``xi``, ``pos``, ``hand``, ``vel``, ``dir``); ``extra``:
  more joint vectors ``[a, b]`` (``p_b - p_a`` of the normalised shared skeleton);
* ``groups``: features modelled jointly by one more GMM; ``seeds`` / ``Ks``: several universal GMMs;
* ``mirror`` / ``tta``: left-right mirrored training copies / test-time averaging;
  ``tta_crops`` = w: the test records' ``crops`` copies averaged with weight w (training copies
  as ``crops`` says);
* ``crops``: temporally cropped training copies ``[start, end]`` (fractions) for the SVM;
  ``speeds``: training copies played faster or slower (factors; linear resampling);
* ``ftp``: a temporal-pyramid DCT descriptor added to the kernel; ``rbf``: RBF on the FV kernel;
* ``rest`` / ``rest_w``: the start pose (mean of the first ``rest`` frames) times ``rest_w`` taken
  off every frame's values; ``zseq``: the sequence's mean pose times ``zseq`` taken off;
* ``parts``: the Fisher-vector parts kept (``means``, ``variances``, ``priors``); ``lw``: weights
  of the pyramid levels (every cell of a level scaled, then the whole L2-normalised again);
  ``balanced``: class-balanced SVM weights; ``etime``: the pyramid cells on a time axis mixed
  with cumulative motion (``(1 - etime)`` uniform ``+ etime`` summed joint speeds of the
  normalised skeleton, smoothed by ``esigma`` frames, plus ``efloor`` times its mean speed);
* ``max_frames``: the universal GMMs fitted on that many evenly spaced training frames;
  ``init_points``: their k-means initialisation on that many (EM on all);
* ``cov``: a Cov3DJ descriptor (covariance of the normalised joint coordinates over the cells of a
  temporal pyramid, Hussein et al. 2013) added to the kernel with weight ``w`` (``alone``: instead
  of the Fisher vectors); ``clf``: ``ridge`` (one-vs-rest least squares on the kernel) or
  ``logreg`` instead of the hinge SVMs; ``reg``: ``reg_covar`` of the universal GMMs;
* ``intra_mode``: ``feature`` normalises every (cell, feature) block instead of every (cell,
  feature, component) block; ``ieps``: soft intra-normalisation, blocks over ``norm + ieps``;
* ``bones``: ``[sigma, copies]`` training copies with the bones of the shared skeleton rescaled
  (one log-normal factor per bone and copy, both sides alike), re-chained from the root, for the
  SVM (``bones_gmm``: for the universal GMMs too); ``trim``: the frames before the first and after
  the last ``trim`` of the cumulative joint motion cut off (training and test alike); ``etime2``:
  a second pyramid (``pyr2``, default ``pyr``) on the motion time axis of ``etime`` = ``etime2``,
  concatenated with the first;
* ``tdim``: the frame's normalised time times ``tdim`` as one more dimension of every feature's
  point; ``cent``: joints whose positions minus their sequence mean (trajectory shape) are more
  vectors (``cent_scale``); ``canon``: every bone of the shared skeleton set to its canonical
  length (the median over the training subjects; ``frame``: per frame, ``seq``: the sequence's
  median length scaled), directions kept, re-chained from the root (Zanfir et al. 2013);
* ``median``: every joint coordinate median-filtered over that many frames; ``bframe``: every
  frame expressed in its own body frame (``yaw``: turned about the vertical only; ``frame``: the
  full hip/spine axes); ``rots``: training copies turned by those degrees about the vertical;
* ``tips``: more vectors ``[a, b]`` whose joints may be the Kinect's hand tips ``hand_l``,
  ``hand_r`` (MSR Action3D's joints 12 and 13, which the shared skeleton leaves out), in the same
  normalised frame (:func:`_hand_tips`);
* ``nap``: the Fisher vectors' leading ``nap`` within-class axes (``nap_mode`` ``subject``: of the
  subjects' class means) projected out (:func:`nap`); ``wccn``: those axes scaled instead;
* ``lsvc``: the app's ``classifier=linear_svm`` (LinearSVC's problem, C=10; sklearn's LinearSVC
  itself with ``loss`` or ``balanced``) instead of one-vs-rest hinge SVMs on the precomputed linear
  kernel (the fast stand-in used for every other row).

Measured here (pooled LOSO accuracy over the 291 training instances, best C of 1/10/100), 2026-12-19:

    {}                                                 87.3   base
    {"acc": 10}                                        88.3   chosen: acceleration 10
    {"acc": 5} / {"acc": 30}                           87.3 / 86.6
    {"sigma": 1} / {"sigma": 2}                        85.9 / 86.9
    {"pca": 1}                                         83.5
    {"K": 32} / {"acc": 10, "K": 24}                   87.6 / 87.6
    {"vel": 20}                                        86.3
    {"seeds": [0, 1, 2]} / {"Ks": [8, 16, 32]}         87.3 / 88.0
    {"joint": 1, "pca": 1, "pca_dims": 48, "K": 64}    79.0   one GMM over the whole pose
    {"mirror": 1} / + "tta" / + "mirror_gmm": 0        83.8 / 82.8 / 82.5
    {"ftp": {"w": 0.5}} / {"ftp": {"w": 1.0}}          83.5 / 75.6
    {"rbf": 1.0} / {"rbf": 3.0}                        86.3 / 80.4
    acc 10 + drop dir / xi / vel / pos / hand          88.3 / 86.9 / 87.3 / 87.6 / 86.6
    acc 10 + extra ARM (the 6 vectors below)           89.3
    acc 10 + drop dir + extra ARM                      89.3   chosen: features=combined_arms
    ... + more arm or leg vectors                      89.0 / 88.0
    ... + groups (joint GMMs over arm vectors)         87.3 - 88.3
    ... + power 0.3                                    89.0
    ... + crops [[0.1, 1], [0, 0.9]]                   90.0
    ... + crops [[0.1, 1], [0, 0.9], [0.2, 1], [0, 0.8]]   90.7

Measured 2026-12-19 (second stop), all on the chosen features (acc 10, drop dir, extra ARM = 89.3):

    ... + max_frames 4000 / 2500                       89.7 / 88.7
    ... + pyr [1, 2, 3, 4] / [1, 2, 4]                 88.3 / 89.0
    ... + K 12 / K 20                                  88.3 / 89.0
    ... + ctx [-4, 4] / [-8, 8]                        89.3 / 88.7
    ... + intra false                                  87.3
    ... + acc 15                                       88.7
    ... + vel 3 / vel 5 / vel 7                        90.0 / 90.4 / 90.0   chosen: encoder.velocity 5
    ... + vel 5, acc 5 / vel 5, acc 20                 88.7 / 90.4

With velocity 5 the app gives 88.73 % on the test subjects (88.36 % with 10), HDM05
leave-one-subject-out stays 99.47 % (features=combined and combined_arms), synthetic 100 %.

Then on vel 5 (90.4):

    ... + K 20 / K 12                                  90.4 / 88.7
    ... + pyr [1, 2, 4]                                88.7
    ... + ctx [-4, 4] / sigma 1 / max_frames 4000      88.0 / 89.3 / 89.3
    ... + seeds [0, 1]                                 90.4
    ... + power 0.4 / 0.6 / 0.7 / 0.8 / 1.0            90.4 / 91.4 / 91.4 / 91.4 / 91.4
                                                       chosen: encoder.power 1 (the tie on the
                                                       plateau broken, before any test run,
                                                       towards the cheapest fast path)

Measured 2026-12-20, on power 1 (91.4; the same with the diagonal feature map of the EM):

    ... + init_points 4096 / 2048                      90.7 / 91.1   not adopted (encoder.init_points
                                                       stays null: k-means on all frames)
    ... + crops [[0.1, 1], [0, 0.9], [0.2, 1], [0, 0.8]]   91.4
    ... + crops [[0.1, 1], [0, 0.9]]                   91.8   one instance more; not adopted (below)
    ... + speeds [0.8, 1.25] / [0.7, 0.85, 1.2, 1.4]   90.4 / 90.4

Measured 2026-12-20 (third stop), on the same base (91.4); none adopted:

    ... + parts means / variances / means, variances, priors   88.0 / 88.0 / 86.9
    ... + balanced                                     91.4
    ... + pyr [1, 2] / [1, 3]                          89.3 / 90.7
    ... + drop pos / hand  (fewer features, cheaper)   90.4 / 90.4
    ... + lw [1, 0.7, 0.7] / [0.7, 1, 1] / [1, 1, 1.4]   91.4 / 91.1 / 90.7
    ... + K 20 / K 24                                  91.1 / 90.0
    ... + acc 15 / vel 4 / vel 6                       90.4 / 90.7 / 90.0
    ... + extra root->wrist l, r                       91.8   one instance more, as crops: not adopted
    ... + extra wrist_l->wrist_r / shoulder->wrist / spine->elbow / hip->wrist   91.4 / 91.4 / 90.0 / 91.8
    ... + balanced, K 20                               91.1
    ... + extra root->wrist + crops [[0.1, 1], [0, 0.9]] / + K 20 / + wrist_l->wrist_r   91.8 / 91.4 / 91.8
    ... + etime 1 / 0.75 / 0.5                         92.1 / 90.0 / 91.4
    ... + etime 1, esigma 1 / esigma 2, efloor 0.2 / efloor 0.1   92.1 / 90.4 / 91.1
    ... + etime 1, K 20 / pyr [1, 2, 4]                90.4 / 90.4
        (pyramid cells on cumulative motion: two instances more at etime 1, but no plateau
        around it, so not adopted)
    ... + rest 5 / rest 5, rest_w 0.5 / zseq 1 / zseq 0.5   86.9 / 89.7 / 89.0 / 89.0
        (the absolute pose carries information: taking the start or mean pose off loses)

Measured 2026-12-23, on the same base (91.4); none adopted:

    ... + cov w 0.25 / 0.5 / 1 / alone                 90.0 / 88.7 / 81.8 / 70.4
    ... + clf ridge / + K 20 / + vel 4 / + vel 6       91.8 / 91.8 / 90.7 / 91.1
    ... + clf logreg                                   89.3
    ... + reg 0.0003 / 0.003 / 0.01                    88.0 / 89.0 / 89.3
    ... + intra_mode feature / ieps 0.01 / 0.05 / 0.2  85.9 / 89.7 / 88.7 / 88.3
    ... + bones [0.05, 2] / [0.1, 2] / [0.1, 4] / [0.2, 2]   91.1 / 91.4 / 91.1 / 90.7
    ... + bones [0.1, 2], bones_gmm                    90.0
    ... + trim 0.01 / 0.02 / 0.04 / 0.07 / 0.1         90.0 / 90.7 / 91.1 / 89.7 / 89.3
    ... + etime2 1 / 0.75 / 0.5 / 1 with pyr2 [2, 3]   91.8 / 91.8 / 91.1 / 91.8
        (other body proportions for the SVM, a second descriptor of the joints' covariance, other
        losses, trimmed rest frames, softer or coarser intra-normalisation: none above the base by
        more than one instance; reg_covar 1e-3 sits on a peak two instances above its neighbours).
        A nearest-neighbour classifier of frames fused with this one did better:
        msr_action3d_nbnn_fusion.py

Measured 2026-12-23 (later), on the same base (91.4); none adopted:

    ... + tdim 1 / 3                                   88.7 / 87.3
    ... + cent wrists / wrists, elbows / wrists, cent_scale 2   90.7 / 90.4 / 90.7
    ... + canon frame / seq                            89.7 / 89.7
        (time inside the GMMs, the hands' trajectory shapes, canonical bone lengths: all below)

Measured 2026-12-23 (stop 23), on the same base (91.4); none adopted:

    ... + median 3 / 5                                 89.3 / 88.0
    ... + bframe yaw / frame                           86.6 / 81.4
    ... + rots [-8, 8] / [-15, 15] / [-25, 25]         89.0 / 89.3 / 89.0
        (joints median-filtered over 3 or 5 frames; every frame in its own body frame, about the
        vertical or fully, instead of the heading of the first frames; training copies turned
        about the vertical: the Kinect's jumps, the body's turns and the view all carry more
        than they cost)
    ... + nap 5 / 20 / 35 / 50 / 65 / 80 / 120 / 160   90.7 / 91.4 / 90.7 / 91.8 / 91.4 / 91.4 / 92.4 / 91.8
    ... + nap 10 / 30 / 80, nap_mode subject           90.4 / 90.0 / 91.1
    ... + wccn 0.1 / 0.3 / 1 / 3 / 10 (all axes)       91.4 / 90.7 / 91.4 / 91.1 / 91.1
        (nuisance attribute projection and within-class covariance normalisation of the Fisher
        vectors, as for speaker SVMs on GMM supervectors: noisy, within two instances but for
        nap 120, and fused with the frame bank (msr_action3d_nbnn_fusion.py --lsvc --svm
        '{"nap": 120}' / '{"nap": 50}' --bank '{}') 93.5 / 93.1 % at best, below the packaged
        fv_nbnn's 94.2 %)

Measured 2026-12-23 (stop 24), on the same base (91.4); none adopted:

    ... + tips wrist->hand l, r / neck->hand l, r / elbow->hand l, r   90.7 / 91.4 / 91.1
        (the hand tips the shared skeleton leaves out: the hand's direction or its place, nothing
        the wrists do not carry already)

ARM = neck->wrist_l, neck->wrist_r, head->wrist_l, head->wrist_r, root->shoulder_l, root->shoulder_r.

The crop augmentation is not in the app (see the issue-12 closing note: on the test subjects it
gave 88.0 % against 88.7 % without, with LinearSVC, so it is reported, not adopted).

Usage::

    /work/bin/hpy experiments/msr_action3d_fisher_explore.py '{"acc": 10}' '{"acc": 10, "drop": ["dir"]}'
    /work/bin/hpy experiments/msr_action3d_fisher_explore.py --test '{"acc": 10, "lsvc": 1}'
"""
import sys, os, time, json, math
HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import numpy as np, torch
import msr_action3d_fisher_cv as M
from haul.encoders.gmm import BatchedGMM
from haul.encoders.fisher import normalise_fv
from sklearn.svm import SVC
torch.set_num_threads(1)
ROOT = os.environ.get("HAUL_MSR_ACTION3D", "/work/shared/data/msr-action3d")
xi, L, S = M.features(ROOT, "/tmp/haul_msr_action3d_combined.npz")


def _position_caches():
    """Normalised shared-skeleton positions of every record, and their left-right mirror, plus
    the features of the mirrored positions (cached under /tmp)."""
    if os.path.exists("/tmp/haul_msr_pos.npz") and os.path.exists("/tmp/haul_msr_mirror.npz"):
        return
    from omegaconf import OmegaConf
    from haul.registry import build_registries
    from haul.recognition import Recognizer
    from haul.data.sources.kinect import MsrAction3DSource
    from haul.preprocess import features_of, shared_positions
    from haul.skeleton.models import SHARED
    reg = build_registries()
    records = MsrAction3DSource(ROOT, min_frames=8, progress=False).load()
    rec = Recognizer(OmegaConf.create(M.APP), reg)
    pos = shared_positions(records, reg, rec.cfg.skeleton)
    names = list(SHARED.joints)
    perm = [names.index(n[:-1] + {"l": "r", "r": "l"}[n[-1]]) if n[-2:] in ("_l", "_r") else i for i, n in enumerate(names)]
    mir = [p[:, perm] * np.array([1, -1, 1], np.float32) for p in pos]  # body frame: y is left
    lengths = np.array([len(p) for p in pos])
    xim = features_of(rec.extractor, mir)
    np.savez("/tmp/haul_msr_mirror.npz", xi=np.concatenate([x.numpy() for x in xim]), lengths=lengths)
    np.savez("/tmp/haul_msr_pos.npz", pos=np.concatenate(pos), mir=np.concatenate(mir), lengths=lengths)


_position_caches()


def _split(a, lengths):
    """Per-record slices of ``a``, the records' frames stacked, ``lengths`` frames each."""
    off = np.concatenate([[0], np.cumsum(lengths)])
    return [a[off[i]:off[i + 1]] for i in range(len(lengths))]


def _rechain(p, bone):
    """Positions (T, J, 3) re-chained from the root of the shared skeleton: joint ``j`` at its
    parent's new position plus ``bone(j, p_j - p_parent)`` (the new bone vectors, (T, 3))."""
    from haul.skeleton.models import SHARED
    q = p.copy()
    for j, pj in enumerate(SHARED.parents):
        if pj >= 0:
            q[:, j] = q[:, pj] + bone(j, p[:, j] - p[:, pj])
    return q


def _side(j):
    """The name of shared joint ``j`` without its side, so that both sides share one factor."""
    from haul.skeleton.models import SHARED
    n = SHARED.joints[j]
    return n[:-2] if n[-2:] in ("_l", "_r") else n


def _cached_features(path, make_positions):
    """Features and positions of ``make_positions()`` (a list of (T, J, 3) arrays), cached in ``path``."""
    if not os.path.exists(path):
        from omegaconf import OmegaConf
        from haul.registry import build_registries
        from haul.recognition import Recognizer
        from haul.preprocess import features_of
        ps = [np.asarray(q, np.float32) for q in make_positions()]
        xs = [x.numpy() for x in features_of(Recognizer(OmegaConf.create(M.APP), build_registries()).extractor, ps)]
        np.savez(path, xi=np.concatenate(xs), pos=np.concatenate(ps), lengths=np.array([len(x) for x in xs]))
    z = np.load(path, allow_pickle=False)
    return _split(z["xi"], z["lengths"]), _split(z["pos"], z["lengths"])


@__import__("functools").lru_cache(maxsize=4)
def _bone_copies(sigma, copies):
    """Features and positions of ``copies`` training copies of every record with the bones of the
    shared skeleton rescaled (per copy, one log-normal factor of spread ``sigma`` per bone, the
    same on both sides), re-chained from the root: other body proportions, the same motion."""
    def make():
        from haul.skeleton.models import SHARED
        out = []
        for k in range(copies):
            rng = np.random.default_rng(1000 + k)
            f = {b: float(np.exp(rng.normal(0, sigma))) for b in sorted({_side(j) for j in range(SHARED.n_joints)})}
            out += [_rechain(p, lambda j, d: f[_side(j)] * d) for p in POS[:N]]  # the originals' positions
        return out
    return _cached_features(f"/tmp/haul_msr_bones_{sigma:g}_{copies}.npz", make)


@__import__("functools").lru_cache(maxsize=2)
def _canonical(mode):
    """Features and positions of every record with each bone of the shared skeleton set to its
    canonical length (the median over the training subjects' records, both sides alike), the
    bone directions kept, re-chained from the root (Zanfir et al. 2013): ``frame``, every frame's
    bone scaled to it; ``seq``, the sequence's median bone length scaled to it."""
    def make():
        from haul.skeleton.models import SHARED
        par, pos = SHARED.parents, POS[:N]
        bl = lambda p, j: np.linalg.norm(p[:, j] - p[:, par[j]], axis=-1)  # noqa: E731  (T,)
        canon = {}
        for i in np.flatnonzero(np.isin(S, M.TRAIN)):
            for j in range(len(par)):
                if par[j] >= 0:
                    canon.setdefault(_side(j), []).append(float(np.median(bl(pos[i], j))))
        canon = {k: float(np.median(v)) for k, v in canon.items()}
        def bone(p):
            def scaled(j, d):
                n = np.linalg.norm(d, axis=-1, keepdims=True) if mode == "frame" else np.median(bl(p, j))
                return canon[_side(j)] * d / np.maximum(n, 1e-6)
            return scaled
        return [_rechain(p, bone(p)) for p in pos]
    return _cached_features(f"/tmp/haul_msr_canon_{mode}.npz", make)


@__import__("functools").lru_cache(maxsize=2)
def _median(width):
    """Features and positions of every record with each joint coordinate median-filtered over
    ``width`` frames (odd; the ends clipped): a joint that jumps for a frame or two is put back."""
    def make():
        return [np.median(p[windows(len(p), width // 2)], axis=1) for p in POS[:N]]
    return _cached_features(f"/tmp/haul_msr_median_{width}.npz", make)


@__import__("functools").lru_cache(maxsize=4)
def _rotated(deg):
    """Features and positions of every record turned by ``deg`` degrees about the vertical (a
    subject facing the camera a little askew): training copies for the SVM."""
    def make():
        a = math.radians(deg); c, s_ = math.cos(a), math.sin(a)
        Rz = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]], np.float32)
        return [p @ Rz.T for p in POS[:N]]
    return _cached_features(f"/tmp/haul_msr_rot_{deg:g}.npz", make)


@__import__("functools").lru_cache(maxsize=2)
def _body_framed(mode):
    """Features and positions of every record expressed in every frame's own body frame
    (``frame``: the full hip/spine axes; ``yaw``: its rotation about the vertical only)."""
    def make():
        from haul.skeleton.shared import _yaw_only, body_axes, normalise
        if mode == "frame":  # the app's own body_frame=frame, on positions already centred and scaled
            return [normalise(p, center="none", scale="none", body_frame="frame") for p in POS[:N]]
        out = []
        for p in POS[:N]:
            R = np.stack([_yaw_only(r) for r in body_axes(p.astype(np.float64))])
            out.append(np.einsum("tji,tkj->tki", R, p.astype(np.float64)))  # p_k @ R_t
        return out
    return _cached_features(f"/tmp/haul_msr_bframe_{mode}.npz", make)


xi = [x.numpy().astype(np.float32) for x in xi]
N = len(xi)
_m = np.load("/tmp/haul_msr_mirror.npz", allow_pickle=False)
xi = xi + _split(_m["xi"], _m["lengths"])  # an npz member is read from the file at every access: once here
XI0 = xi

@__import__("functools").lru_cache(maxsize=1)
def _hand_tips():
    """The Kinect's hand tips (``hand_left``, ``hand_right``, which the shared skeleton leaves out)
    of every original record, (T, 2, 3), in the normalised frame of its shared-skeleton positions
    (:func:`haul.skeleton.shared.normalise` of the shared joints with the tips after them: it reads
    the shared joints by index, so the tips take the same root, heading and scale); cached under /tmp."""
    path = "/tmp/haul_msr_hand_tips.npz"
    if not os.path.exists(path):
        from haul.data.sources.kinect import MsrAction3DSource
        from haul.registry import build_registries
        from haul.skeleton.shared import normalise, to_shared
        reg = build_registries()
        tips = []
        for r in MsrAction3DSource(ROOT, min_frames=8, progress=False).load():
            model = reg.skeletons.get(r.skeleton)
            P = r.uniform_positions()
            h = [model.joints.index(n) for n in ("hand_left", "hand_right")]
            tips.append(normalise(np.concatenate([to_shared(P, model), P[:, h]], 1))[:, -2:])
        np.savez(path, tips=np.concatenate(tips), lengths=np.array([len(t) for t in tips]))
    z = np.load(path, allow_pickle=False)
    return _split(z["tips"], z["lengths"])


def windows(T, r):
    """Frame indices (T, 2 r + 1) of every frame's window of r frames each side, clipped at the ends."""
    return np.clip(np.arange(T)[:, None] + np.arange(-r, r + 1)[None], 0, T - 1)

def smooth(x, sigma):
    if sigma <= 0: return x
    r = int(math.ceil(3 * sigma)); k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2); k /= k.sum()
    return np.einsum("k,tk...->t...", k, x[windows(x.shape[0], r)])

def deriv(x):
    T = x.shape[0]
    if T < 2: return np.zeros_like(x)
    v = np.empty_like(x); v[1:-1] = (x[2:] - x[:-2]) * 0.5; v[0] = x[1] - x[0]; v[-1] = x[-1] - x[-2]; return v

_p = np.load("/tmp/haul_msr_pos.npz", allow_pickle=False)
POS = _split(_p["pos"], _p["lengths"]) + _split(_p["mir"], _p["lengths"])
BLOCKS = {"xi": range(0, 10), "pos": range(10, 19), "hand": range(19, 20), "vel": range(20, 24), "dir": range(24, 34)}
J = ['root', 'spine', 'neck', 'head', 'shoulder_l', 'elbow_l', 'wrist_l', 'shoulder_r', 'elbow_r', 'wrist_r', 'hip_l', 'knee_l', 'ankle_l', 'hip_r', 'knee_r', 'ankle_r']
def feats_of(i, o):
    i0 = i; i = i if i < 2 * N else i % N
    x, pos = XI0[i], POS[i]
    if o.get("bones") and i0 >= 2 * N:  # a copy with other bone lengths (no crop or speed with it)
        bx, bp = _bone_copies(*o["bones"]); x, pos = bx[i0 - 2 * N], bp[i0 - 2 * N]
    if o.get("canon") and i0 < N:  # canonical bone lengths (originals only)
        cx, cp = _canonical(o["canon"]); x, pos = cx[i0], cp[i0]
    if o.get("bframe") and i0 < N:  # every frame in its own body frame (originals only)
        bx, bp = _body_framed(o["bframe"]); x, pos = bx[i0], bp[i0]
    if o.get("rots") and i0 >= 2 * N:  # a copy turned about the vertical (no crop or speed with it)
        rx, rp = _rotated(o["rots"][i0 // N - 2]); x, pos = rx[i0 % N], rp[i0 % N]
    if o.get("median") and i0 < N:  # median-filtered joints (originals only)
        mx, mp = _median(o["median"]); x, pos = mx[i0], mp[i0]
    if o.get("drop"):
        keep = [k for b, r in BLOCKS.items() if b not in o["drop"] for k in r]; x = x[:, keep]
    if o.get("tips") and i0 < N:  # more vectors to or from the hand tips (originals only)
        p = np.concatenate([pos, _hand_tips()[i0]], 1); JT = J + ["hand_l", "hand_r"]
        ex = np.stack([p[:, JT.index(b)] - p[:, JT.index(a)] for a, b in o["tips"]], 1)
        x = np.concatenate([x, ex.astype(np.float32)], 1)
    if o.get("extra"):
        p = pos; ex = np.stack([p[:, J.index(b)] - p[:, J.index(a)] for a, b in o["extra"]], 1)
        x = np.concatenate([x, ex.astype(np.float32)], 1)
    if o.get("cent"):  # joints' positions minus their mean over the sequence (trajectory shape), as more vectors
        p = pos; ex = np.stack([p[:, J.index(j)] - p[:, J.index(j)].mean(0) for j in o["cent"]], 1)
        x = np.concatenate([x, (o.get("cent_scale", 1.0) * ex).astype(np.float32)], 1)
    if i0 >= 2 * N and not o.get("bones") and not o.get("rots"):
        k, crops = i0 // N - 2, o.get("crops", [])
        T = x.shape[0]
        if k < len(crops):
            c = crops[k]; a, b = int(round(c[0] * T)), max(int(round(c[1] * T)), int(round(c[0] * T)) + 3)
            x = x[a:b]
        else:  # played at another speed: linear resampling to T / speed frames
            n = max(int(round(T / o["speeds"][k - len(crops)])), 3)
            src = np.linspace(0, T - 1, n); lo = np.floor(src).astype(int); hi = np.minimum(lo + 1, T - 1)
            f = (src - lo)[:, None, None].astype(np.float32); x = x[lo] * (1 - f) + x[hi] * f
    if o.get("trim"):  # the frames before the first / after the last ``trim`` of the cumulative motion cut off
        p = pos; T = len(p)
        if T > 3:
            sp = np.linalg.norm(np.diff(p, axis=0), axis=-1).sum(-1); c = np.concatenate([[0.0], np.cumsum(sp)])
            c = c / c[-1] if c[-1] > 0 else np.linspace(0, 1, T)
            a, b = int(np.searchsorted(c, o["trim"], "right")) - 1, int(np.searchsorted(c, 1 - o["trim"], "left")) + 1
            a, b = max(a, 0), min(b, T)
            if b - a >= 3 and x.shape[0] == T: x = x[a:b]
    if o.get("rest"):  # the start pose (mean of the first ``rest`` frames) times rest_w taken off every frame
        x = x - o.get("rest_w", 1.0) * x[:o["rest"]].mean(0, keepdims=True)
    if o.get("zseq"):  # the sequence's mean pose times zseq taken off
        x = x - o["zseq"] * x.mean(0, keepdims=True)
    return x

def points(x, o):
    x = smooth(x, o.get("sigma", 0))
    p = [x]
    v = deriv(x)
    if o.get("vel", 10): p.append(v * o.get("vel", 10))
    if o.get("acc", 0): p.append(deriv(v) * o["acc"])
    T = x.shape[0]
    if o.get("tdim"):  # the frame's normalised time times tdim as one more dimension of every feature's point
        t = np.linspace(0, 1, T) if T > 1 else np.zeros(1)
        p.append(np.broadcast_to((o["tdim"] * t)[:, None, None], (T, x.shape[1], 1)).astype(x.dtype))
    for off in o.get("ctx", []):
        j = np.clip(np.arange(T) + off, 0, T - 1); p.append((x[j] - x) * o.get("ctx_scale", 3.0))
    return np.concatenate(p, -1)  # (T, F, D)

def motion_times(i, o):
    """Normalised time of every frame of record ``i``: uniform, or with ``etime`` = a, the mix
    (1 - a) uniform + a cumulative motion (summed joint speeds of the normalised skeleton)."""
    p = POS[i if i < 2 * N else i % N]; T = len(p)
    u = np.linspace(0, 1, T) if T > 1 else np.zeros(1)
    a = o.get("etime", 0.0)
    if not a or T < 2: return u
    sp = np.linalg.norm(np.diff(p, axis=0), axis=-1).sum(-1)  # (T-1,)
    sp = smooth(sp[:, None], o.get("esigma", 0.0))[:, 0] + o.get("efloor", 0.0) * sp.mean()
    c = np.concatenate([[0.0], np.cumsum(sp)]); c = c / c[-1] if c[-1] > 0 else u
    return (1 - a) * u + a * c

def fv_stats(P, w, mu, var, pyr, t=None):
    # P (T,F,D) -> blocks (C,F,K,2D)
    T, F, D = P.shape
    sd = np.sqrt(var); z = (P[:, :, None, :] - mu) / sd
    lp = np.log(w) - 0.5 * (z * z).sum(-1) - np.log(sd).sum(-1)
    lp -= lp.max(-1, keepdims=True); g = np.exp(lp); g /= g.sum(-1, keepdims=True)
    if t is None: t = np.linspace(0, 1, T) if T > 1 else np.zeros(1)
    rows = []
    for lv in pyr:
        c = np.minimum((t * lv).astype(int), lv - 1); rows.append(c[None] == np.arange(lv)[:, None])
    A = np.concatenate(rows).astype(np.float64); A /= np.maximum(A.sum(1, keepdims=True), 1)
    C = A.shape[0]
    m = (A @ (g[..., None] * z).reshape(T, -1)).reshape(C, F, -1, D) / np.sqrt(w)[..., None]
    v = (A @ (g[..., None] * (z * z - 1)).reshape(T, -1)).reshape(C, F, -1, D) / np.sqrt(2 * w)[..., None]
    pr = ((A @ g.reshape(T, -1)).reshape(C, F, -1) - w) / np.sqrt(w)
    return np.concatenate([m, v, pr[..., None]], -1)  # (C, F, K, 2D + 1): means, variances, priors

def parts_of(st, o):
    """The ``parts`` of the (C, F, K, 2D) blocks kept: ``means`` (first D), ``variances`` (last D)."""
    parts = o.get("parts", ["means", "variances"])
    D = st.shape[-1] // 2
    sl = {"means": slice(0, D), "variances": slice(D, 2 * D), "priors": slice(2 * D, 2 * D + 1)}
    return np.concatenate([st[..., sl[p]] for p in parts], -1)

def ftp(x, o):
    """Low-frequency DCT coefficients per channel over pyramid segments of the sequence resampled to n frames."""
    n, k = o.get("n", 32), o.get("k", 6)
    x = x.reshape(x.shape[0], -1)
    if o.get("vel"): x = np.concatenate([x, deriv(x) * o["vel"]], 1)
    T = x.shape[0]; src = np.linspace(0, T - 1, n)
    y = np.stack([np.interp(src, np.arange(T), x[:, c]) for c in range(x.shape[1])], 1)  # (n, ch)
    out = []
    for lv in o.get("levels", [1, 2]):
        for seg in np.array_split(y, lv):
            m = len(seg); basis = np.cos(np.pi * (np.arange(m)[:, None] + 0.5) * np.arange(k)[None] / m)
            out.append((basis.T @ seg / m).reshape(-1))
    return np.concatenate(out)

def cov3dj(i, o):
    """Covariance of the normalised joint coordinates over each cell of a temporal pyramid
    (Hussein et al., IJCAI 2013: Cov3DJ), upper triangles concatenated; ``vel`` adds the
    coordinates' velocities to the covariance's variables."""
    p = POS[i if i < 2 * N else i % N]; T = len(p); x = p.reshape(T, -1).astype(np.float64)
    if o.get("vel"): x = np.concatenate([x, deriv(x) * o["vel"]], 1)
    iu = np.triu_indices(x.shape[1]); out = []
    t = np.linspace(0, 1, T) if T > 1 else np.zeros(1)
    for lv in o.get("levels", [1, 2, 3]):
        c = np.minimum((t * lv).astype(int), lv - 1)
        for k in range(lv):
            seg = x[c == k] if (c == k).sum() >= 2 else x
            d = seg - seg.mean(0); out.append((d.T @ d / len(seg))[iu])
    return np.concatenate(out)

def fit_gmm(pts, K, seed=0, init_points=None, reg=1e-3):
    g = BatchedGMM(K, covariance_type="diag", reg_covar=reg, tol=1e-3, max_iter=100, init="kmeans++", init_iter=10,
                   init_points=init_points, random_state=seed, dtype=torch.float64).fit(torch.from_numpy(np.ascontiguousarray(pts.transpose(1, 0, 2))).double())
    w = g.weights_.clamp_min(1e-8); w = (w / w.sum(-1, keepdim=True)).numpy()
    return w, g.means_.numpy(), torch.diagonal(g.covariances_, dim1=-2, dim2=-1).clamp_min(1e-12).numpy()

def pca_fit(pts):  # pts (N,F,D) -> per-feature mean, rotation (F,D,D)
    mu = pts.mean(0); X = pts - mu
    cov = np.einsum("nfd,nfe->fde", X, X) / len(X)
    ev, V = np.linalg.eigh(cov)
    return mu, V / np.sqrt(ev + 1e-6)[:, None, :]

def encode_all(o, fit_idx, idx):
    K, pyr = o.get("K", 16), o.get("pyr", (1, 2, 3))
    P = {i: points(feats_of(i, o), o) for i in set(fit_idx) | set(idx)}
    if o.get("joint"):  # one GMM over all features jointly (after PCA)
        for i in P: P[i] = P[i].reshape(P[i].shape[0], 1, -1)
    pts = np.concatenate([P[i] for i in fit_idx])
    if o.get("pca"):
        mu, R = pca_fit(pts)
        nd = o.get("pca_dims")
        tr = lambda p: np.einsum("tfd,fde->tfe", p - mu, R[:, :, ::-1][:, :, :nd] if nd else R)
        P = {i: tr(p) for i, p in P.items()}; pts = tr(pts)
    if o.get("max_frames") and len(pts) > o["max_frames"]:  # as FisherEncoder(max_frames=...)
        pts = pts[np.linspace(0, len(pts) - 1, o["max_frames"]).astype(np.int64)]
    out = {}
    for seed, K in zip(o.get("seeds", [0] * len(o.get("Ks", [K]))), o.get("Ks", [K] * len(o.get("seeds", [0])))):
        w, mu_, var = fit_gmm(pts, K, seed, o.get("init_points"), o.get("reg", 1e-3))
        for i in idx:
            t = motion_times(i, o) if o.get("etime") else None
            st = torch.from_numpy(parts_of(fv_stats(P[i], w, mu_, var, pyr, t), o))[None]
            if o.get("intra_mode") == "feature":  # every (cell, feature) block, all components together
                st = st / st.flatten(-2).norm(dim=-1)[..., None, None].clamp_min(1e-12)
            elif o.get("ieps") is not None:  # soft intra: blocks over (norm + ieps)
                st = st / (st.norm(dim=-1, keepdim=True) + o["ieps"])
            v = normalise_fv(st, o.get("power", 0.5), o.get("intra", True) and not o.get("intra_mode")
                             and o.get("ieps") is None).numpy()[0]
            if o.get("lw"):  # pyramid level weights: every cell of level l times lw[l], then L2 again
                cw = np.concatenate([[wl] * lv for wl, lv in zip(o["lw"], pyr)])
                v = (v.reshape(len(cw), -1) * cw[:, None]).reshape(-1); v /= np.linalg.norm(v)
            out.setdefault(i, []).append(v)
            if o.get("etime2"):  # a second pyramid on the motion time axis, concatenated
                st = torch.from_numpy(parts_of(fv_stats(P[i], w, mu_, var, o.get("pyr2", pyr),
                                                        motion_times(i, {**o, "etime": o["etime2"]})), o))[None]
                out[i].append(normalise_fv(st, o.get("power", 0.5), o.get("intra", True)).numpy()[0])
    for gi, (grp, Kg) in enumerate(o.get("groups", [])):
        Pg = {i: P[i][:, grp].reshape(P[i].shape[0], 1, -1) for i in P}
        ptsg = np.concatenate([Pg[i] for i in fit_idx])
        w, mu_, var = fit_gmm(ptsg, Kg, 0)
        for i in idx:
            st = torch.from_numpy(fv_stats(Pg[i], w, mu_, var, pyr))[None]
            out[i].append(o.get("gw", 1.0) * normalise_fv(st, o.get("power", 0.5), o.get("intra", True)).numpy()[0])
    return np.stack([np.concatenate(out[i]) / math.sqrt(len(out[i])) for i in idx])

def ovr(Ktr, ytr, Kte, C, balanced=False):
    cls = np.unique(ytr)
    cw = "balanced" if balanced else None
    return cls, np.stack([SVC(kernel="precomputed", C=C, class_weight=cw).fit(Ktr, ytr == c).decision_function(Kte) for c in cls], 1)

CS = (1.0, 10.0, 100.0)

def classify(o, R, Kf, a, b, ytr, C):
    """Classes and scores (len(b), classes) of the rows ``b`` of representations ``R`` (kernel
    ``Kf = R Rᵀ``, plus any added descriptor) from a classifier trained on the rows ``a``:
    ``lsvc`` (the app's linear_svm), ``clf`` ridge or logreg, else the hinge SVMs on the kernel."""
    if o.get("lsvc") and not (o.get("loss") or o.get("balanced")):  # the app's classifier=linear_svm
        from haul.classifiers.linear import LinearSVMClassifier
        m = LinearSVMClassifier(C=C).fit(R[a], ytr)
        return m.classes_, m.decision_function(R[b])
    if o.get("lsvc"):
        from sklearn.svm import LinearSVC
        m = LinearSVC(C=C, max_iter=5000, random_state=0, loss=o.get("loss", "squared_hinge"),
                      class_weight="balanced" if o.get("balanced") else None).fit(R[a], ytr)
        return m.classes_, m.decision_function(R[b])
    if o.get("clf") == "ridge":  # one-vs-rest least squares on the kernel, alpha = 1 / C
        cls = np.unique(ytr); Y = np.where(ytr[:, None] == cls[None], 1.0, -1.0)
        return cls, Kf[np.ix_(b, a)] @ np.linalg.solve(Kf[np.ix_(a, a)] + np.eye(len(a)) / C, Y)
    if o.get("clf") == "logreg":
        from sklearn.linear_model import LogisticRegression
        m = LogisticRegression(C=C, max_iter=2000).fit(R[a], ytr)
        return m.classes_, m.decision_function(R[b])
    return ovr(Kf[np.ix_(a, a)], ytr, Kf[np.ix_(b, a)], C, bool(o.get("balanced")))
def fold_kernel(o, itr, ite):
    """The representations ``R``, kernel ``Kf``, training rows ``a``, test rows ``b`` and training
    records ``trn`` (augmented copies included) of a fold; itr/ite index the originals."""
    mir, tta = o.get("mirror", 0), o.get("tta", 0)
    fit = np.concatenate([itr, itr + N]) if o.get("mirror_gmm", mir) else itr
    trn = np.concatenate([itr, itr + N]) if mir else itr
    n_aug = len(o.get("crops", [])) + len(o.get("speeds", [])) + (o["bones"][1] if o.get("bones") else 0) + len(o.get("rots", []))
    if n_aug:
        trn = np.concatenate([trn] + [itr + (2 + k) * N for k in range(n_aug)])
    if o.get("bones_gmm"):  # the universal GMMs on the bone copies' frames too
        fit = np.concatenate([fit] + [itr + (2 + k) * N for k in range(n_aug)])
    tst = np.concatenate([ite, ite + N]) if tta else ite
    if o.get("tta_crops"):  # the test records' crop copies too (the crops are the first copies)
        tst = np.concatenate([ite] + [ite + (2 + k) * N for k in range(len(o["crops"]))])
    allx = np.concatenate([trn, tst])
    R = encode_all(o, fit, allx); a = np.arange(len(trn)); b = np.arange(len(trn), len(allx))
    if o.get("nap"):  # nuisance attribute projection: the top within-class directions taken off
        R = nap(R, a, trn, o)
    Kf = R @ R.T
    if o.get("ftp"):
        F_ = np.stack([ftp(xi[i], o["ftp"]) for i in allx]); mu, sd = F_[a].mean(0), F_[a].std(0) + 1e-6
        F_ = (F_ - mu) / sd; F_ /= np.linalg.norm(F_, axis=1, keepdims=True)
        Kf = Kf + o["ftp"].get("w", 1.0) ** 2 * (F_ @ F_.T)
    if o.get("cov"):
        F_ = np.stack([cov3dj(i, o["cov"]) for i in allx])
        if o["cov"].get("std", 1): mu, sd = F_[a].mean(0), F_[a].std(0) + 1e-6; F_ = (F_ - mu) / sd
        F_ /= np.linalg.norm(F_, axis=1, keepdims=True)
        Kf = (0.0 if o["cov"].get("alone") else 1.0) * Kf + o["cov"].get("w", 1.0) ** 2 * (F_ @ F_.T)
    if o.get("rbf"):
        d = np.diag(Kf); Kf = np.exp(-o["rbf"] * (d[:, None] + d[None] - 2 * Kf))
    return R, Kf, a, b, trn

def nap(R, a, trn, o):
    """``R`` with its ``nap`` leading nuisance directions projected out (Solomonoff et al. 2005,
    speaker SVMs on GMM supervectors): the principal axes of the training rows ``a``'s deviations
    from their class means (``nap_mode`` ``within``), or of the subjects' class means from the
    class means (``subject``: a subject's style), each row then L2-normalised again (``renorm``);
    with ``wccn`` = a, the axes are scaled instead (within-class covariance normalisation)."""
    y, subj = L[trn % N], S[trn % N]
    Ra = R[a].astype(np.float64); D = np.empty_like(Ra)
    for c in np.unique(y):
        m = y == c; mu = Ra[m].mean(0)
        if o.get("nap_mode", "within") == "subject":
            for s_ in np.unique(subj[m]):
                k = m & (subj == s_); D[k] = Ra[k].mean(0) - mu
        else:
            D[m] = Ra[m] - mu
    w, V = np.linalg.eigh(D @ D.T)
    top = np.argsort(w)[::-1][:o["nap"]]
    top = top[w[top] > 1e-9 * w.max()]
    U = (D.T @ V[:, top]) / np.sqrt(w[top])  # (R, k) orthonormal
    if o.get("wccn"):  # soft: each within-class axis scaled by sqrt(lam / (var + lam)), lam = wccn x mean var
        var = w[top] / len(a); lam = o["wccn"] * var.mean()
        out = R + ((R.astype(np.float64) @ U) * (np.sqrt(lam / (var + lam)) - 1.0)) @ U.T
    else:
        out = R - (R.astype(np.float64) @ U) @ U.T
    if o.get("renorm", 1):
        out /= np.linalg.norm(out, axis=1, keepdims=True) + 1e-12
    return out.astype(R.dtype)

def test_time_average(o, sc, n):
    """The scores (n, classes) of the n test records from those of their test-time copies: with
    ``tta``, the sum with the mirrored copy's; with ``tta_crops`` = w, the original's plus w times
    each ``crops`` copy's, over 1 + w · copies."""
    if o.get("tta", 0):
        return sc[:n] + sc[n:]
    if o.get("tta_crops"):
        s = sc.reshape(-1, n, sc.shape[-1]); w = o["tta_crops"]
        return (s[0] + w * s[1:].sum(0)) / (1 + w * (len(s) - 1))
    return sc

def fold_scores(o, itr, ite, C):
    """Classes and scores (len(ite), classes) of the test records of a fold at ``C``."""
    R, Kf, a, b, trn = fold_kernel(o, itr, ite)
    cls, sc = classify(o, R, Kf, a, b, L[trn % N], C)
    return cls, test_time_average(o, sc, len(ite))

def run_fold(o, itr, ite):
    """Accuracy per C; itr/ite index the originals."""
    R, Kf, a, b, trn = fold_kernel(o, itr, ite); out = {}
    for C in CS:
        if o.get("lsvc") and C != 10.0: out[C] = 0; continue
        cls, sc = classify(o, R, Kf, a, b, L[trn % N], C)
        sc = test_time_average(o, sc, len(ite))
        out[C] = int((cls[sc.argmax(1)] == L[ite]).sum())
    return out

def loso(o, keep=False):
    idx = np.flatnonzero(np.isin(S, M.TRAIN)); corr = {C: 0 for C in CS}
    for s in M.TRAIN:
        r = run_fold(o, idx[S[idx] != s], idx[S[idx] == s])
        for C in CS: corr[C] += r[C]
    return {C: corr[C] / len(idx) for C in CS}

def test(o, C):
    itr, ite = np.flatnonzero(np.isin(S, M.TRAIN)), np.flatnonzero(np.isin(S, M.TEST))
    R = encode_all(o, itr, np.concatenate([itr, ite])); a = np.arange(len(itr)); b = np.arange(len(itr), len(R))
    Kf = R @ R.T; cls, sc = ovr(Kf[np.ix_(a, a)], L[itr], Kf[np.ix_(b, a)], C)
    return float(np.mean(cls[sc.argmax(1)] == L[ite]))

def test_accuracy(o, C=10.0):
    """Train on subjects 1,3,5,7,9, test on 2,4,6,8,10 (for the chosen row only)."""
    itr, ite = np.flatnonzero(np.isin(S, M.TRAIN)), np.flatnonzero(np.isin(S, M.TEST))
    return run_fold(o, itr, ite)[C] / len(ite)


if __name__ == "__main__":
    if sys.argv[1:2] == ["--test"]:
        for arg in sys.argv[2:]:
            print(arg, f"test {100 * test_accuracy(json.loads(arg)):.2f} %", flush=True)
        sys.exit(0)
    for arg in sys.argv[1:]:
        o = json.loads(arg); t0 = time.time()
        r = loso(o)
        print(json.dumps(o), " ".join(f"C={C:g}:{100*v:.1f}" for C, v in r.items()), f"[{time.time()-t0:.0f}s]", flush=True)
