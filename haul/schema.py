"""Structured configs (dataclasses) that type-check every config group of the haul app.

Each group option's YAML extends its schema from the ConfigStore (``defaults: [<name>_schema]``),
so ``encoder.K=abc`` fails at composition with an error naming the key.  The dataclasses are
also the one source of defaults of the classes (``GMMEncoder``, ``SVMClassifier``, the
estimators in :mod:`haul.estimators`): their keyword defaults are read from here.  Plugins may ship
plain YAML options, or extend :class:`EncoderBase` etc. the same way.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional

from omegaconf import MISSING


@dataclass
class DatasetConfig:
    """``dataset``: which source reads what, and the evaluation split."""

    name: str = "synthetic"
    source: str = "synthetic"
    root: Optional[str] = None
    classes: Optional[List[str]] = None
    train_subjects: Optional[List[str]] = field(default_factory=lambda: ["1", "2", "3", "4"])
    test_subjects: Optional[List[str]] = field(default_factory=lambda: ["5", "6"])
    protocol: str = "split"  # split | loso
    min_frames: int = 15
    max_gap: int = 10
    max_coord: float = 10.0  # metres: a file with a larger |coordinate| is a data format error
    options: Dict[str, Any] = field(default_factory=dict)


@dataclass
class SkeletonConfig:
    """``skeleton``: the shared skeleton and its normalisation."""

    name: str = "shared"
    center: str = "frame"
    scale: str = "height"
    body_frame: str = "heading"
    reference_frames: int = 10


@dataclass
class FeaturesConfig:
    name: str = "limb_diff"
    pairs: Optional[List[List[str]]] = None
    singularity_fix: bool = True


@dataclass
class CombinedFeaturesConfig(FeaturesConfig):
    """``features=combined``: ξ plus joint positions, hand-to-hand, arm velocities, bone directions."""

    name: str = "combined"
    eps: float = 1e-6
    positions: Any = None  # null = default list, [] = block off, [[a, b], ...] or a list name
    hands: Any = None
    velocities: Any = None
    directions: Any = None
    velocity_scale: float = 1.0


@dataclass
class AlignerConfig:
    name: str = "dtw"
    length: int = 200
    window: Optional[int] = None
    reference: str = "medoid"


@dataclass
class EncoderBase:
    """Keys every encoder has."""

    name: str = MISSING
    K: int = 10


@dataclass
class GMMEncoderConfig(EncoderBase):
    name: str = "gmm"
    covariance_type: str = "full"  # full | diag
    init: str = "kmeans++"  # kmeans++ | time_bins
    n_init: int = 1
    reg_covar: float = 1e-2
    tol: float = 1e-3
    max_iter: int = 100
    batch_size: Optional[int] = None
    representation: List[str] = field(default_factory=lambda: ["means", "priors", "covariances"])


@dataclass
class FisherEncoderConfig(EncoderBase):
    """``encoder=fisher``: Fisher vectors against one universal GMM per feature (haul.encoders.fisher)."""

    name: str = "fisher"
    K: int = 16
    velocity: float = 5.0  # scale of dxi/dframe appended to every xi; 0: no velocity
    acceleration: float = 10.0  # scale of d2xi/dframe2 appended to every xi; 0: no acceleration
    time: bool = False  # include the normalised time in the GMM points
    pyramid: List[int] = field(default_factory=lambda: [1, 2, 3])
    representation: List[str] = field(default_factory=lambda: ["means", "variances"])
    power: float = 1.0  # sign(v)|v|^power per value; 1: no power step (LOSO-chosen, see encoder/fisher.yaml)
    intra: bool = True  # L2-normalise every (cell, feature, component) block after the power step
    reg_covar: float = 1e-3
    tol: float = 1e-3
    max_iter: int = 100
    init: str = "kmeans++"
    init_iter: int = 10
    init_points: Optional[int] = None  # k-means initialisation on at most this many frames (EM on all); null: all
    max_frames: Optional[int] = None


@dataclass
class ClassifierBase:
    name: str = MISSING


@dataclass
class SVMConfig(ClassifierBase):
    name: str = "svm"
    C: float = 1000.0
    gamma: str = "scale"  # scale | auto | a number
    gamma_factor: float = 0.003
    grid_search: bool = False
    C_grid: List[float] = field(default_factory=lambda: [1.0, 10.0, 100.0])
    gamma_grid: List[str] = field(default_factory=lambda: ["scale"])


@dataclass
class LinearSVMConfig(ClassifierBase):
    """``classifier=linear_svm``: one-against-rest linear SVM (haul.classifiers.linear)."""

    name: str = "linear_svm"
    C: float = 10.0
    max_iter: int = 5000  # liblinear's iterations (more samples than dimensions); Newton's: at most 100


@dataclass
class NBNNFusionConfig(LinearSVMConfig):
    """``classifier=fv_nbnn``: the linear SVM fused with NBNN over frames (haul.classifiers.nbnn)."""

    name: str = "fv_nbnn"
    beta: float = 0.3  # weight of the standardised NBNN class distances (0: the linear SVM alone)
    context: List[int] = field(default_factory=lambda: [-6, -3, 3, 6])  # frame offsets of the differences
    pca: Optional[int] = 64  # principal axes kept of the standardised frame descriptors (null: all)
    time_scale: float = 10.0  # weight of the frame's normalised time in the descriptor
    centers: Optional[int] = 128  # k-means centres per class (null: every training frame)


@dataclass
class StreamConfig:
    """``task=stream``: sliding-window labelling of one long recording (haul.tasks.stream)."""

    window: int = 30  # frames per window, at the model's rate (2 s of a 15 fps model; a 30 fps stream's 59 frames)
    hop: int = 5  # frames between window starts, at the model's rate
    smooth: int = 1  # scores averaged over this many consecutive windows (1: none)
    live_window: Optional[int] = 20  # the label printed as the frames come: of the last window of this many frames (model's rate), shorter than window so that it follows a change sooner; null: the windows above (experiments/stream_cv.py --live)
    live_hop: int = 1  # frames between the printed windows' starts, at the model's rate
    live_memory: Optional[int] = 1024  # input=-: the class scores of only this many last live windows are kept (a display reads them as they come; null: all), so a session of days holds little
    live_lag: float = 0.0  # also the label of the frame this many seconds back, from the live windows over it that have ended (haul.stream.OnlineRecognizer.lagged_label; more often right, for a robot that can act that late; experiments/stream_cv.py --lag): input=- adds it to each printed window, live_labels.csv a lagged_label column, timeline.png a row, a labelled file gets lagged_frame_accuracy; 0: none
    live_switch: float = 0.0  # the printed label: a change of class costs this many seconds of the median lead, from the windows so far (haul.stream.LiveSwitch; 0: each window's own best class; experiments/stream_cv.py --live)
    skeleton: Optional[str] = None  # input=-: skeleton model of the frames on stdin (null: the model's training one)
    up: str = "y"  # input=-: the frames' vertical axis: y (a Kinect's camera space, as every dataset file), -y (y down: Azure Kinect) or z (haul's)
    units: str = "m"  # input=-: the frames' unit of length: m (Kinect v1, v2) or mm (Azure Kinect)
    columns: int = 3  # input=-: numbers per joint: 3 (x y z) or 4 (x y z and the sensor's tracking state of the joint)
    min_state: float = 1.0  # columns=4: a frame with a used joint's state below this has no skeleton (Kinect: 0 not tracked, 1 inferred, 2 tracked)
    fps: Optional[float] = None  # frame rate of the input (null: input=- at the model's rate, a file at its source's)
    timestamps: bool = False  # input=-: each line starts with the frame's time in seconds (frames put on the model's rate by it)
    format: str = "text"  # input=-: each window on stdout as text (start end label ms) or jsonl (a JSON object with its scores), or status: one line drawn again in place, each body's label on screen and for how long, for a person to read; a file input: jsonl also writes them to live_windows.jsonl
    bodies: bool = False  # input=-: each line is one body's frame, its id (an integer) after the time: every person tracked labelled apart; a file: every person in it (a source whose files hold several: msr, ntu_rgbd, csv with a body column)
    body_timeout: Optional[float] = 5.0  # bodies with timestamps: a body not seen for this many seconds has left (its last window labelled then; its id seen again is a new body, ID#2); null: never
    bad_lines: str = "skip"  # input=-: a bad line after the first frame: skip (a warning, counted in metrics.json), stop (the session ends there, its frames kept) or error (exit 2; the session's input kept for stream.recover); a bad first frame is always an error
    max_bad_lines: int = 30  # input=-: this many bad lines in a row end the session as stop does (a sensor bridge gone wrong)
    clock_restart: Optional[float] = 1.0  # input=- with timestamps (and OnlineRecognizer.push(frame, t)): a time more than this many seconds before the previous line's is the sensor's clock restarting, and the times from there follow on (a warning; clock_jumps in metrics.json; sensor_time in frame_labels.csv the sensor's own); null: a bad line, as a smaller step back always is
    max_pause: Optional[float] = 600.0  # input=- with timestamps (and OnlineRecognizer.push(frame, t)): a time more than this many seconds after the previous line's is the clock jumping ahead (a corrupted time), followed on as a restart is; a shorter pause is filled with untracked frames; null: every pause is
    journal_sync: Optional[float] = 1.0  # stream.journal: seconds between two fsync of the session's input, by a thread of its own (a power cut loses at most that long; a frame's label never waits for the disk); null: none (a kill or crash still loses nothing)
    journal: bool = True  # input=-: every line read is on disk as it comes (live_input.txt in the run folder), so a session killed or crashed is recovered by stream.recover
    recover: Optional[str] = None  # the run folder of a live session killed or failed before it wrote its files: its kept input labelled again into this run (the session's model and stream options)
    snapshot: bool = False  # with stream.recover: label what the session (running or kept) has read so far into this run, without locking, changing or removing anything of it
    max_gap: int = 10  # longest run of untracked frames (all zero or NaN) interpolated inside a window
    min_tracked: float = 0.5  # a window needs a usable run of this fraction of its frames, else it is 'untracked'
    weight: str = "flat"  # frame labels: how a window's scores count for its frames: flat, tail (in proportion to the distance from its start: for a mode.train_transitions model, which names the action a window ends in) or triangle (haul.stream.window_profile; experiments/stream_cv.py)
    switch: float = 0.75  # frame labels: a change of class costs this many seconds of the median lead (0: each frame its best class; experiments/stream_cv.py)


@dataclass
class RobotConfig:
    """``robot``: the embodiment (``name: null`` skips the robot stage)."""

    name: Optional[str] = None


@dataclass
class NaoConfig(RobotConfig):
    """``robot=nao``: haul's own NAO H25 V5 (see haul/config/robot/nao.yaml for the values)."""

    name: Optional[str] = "nao"
    joints: List[str] = field(default_factory=list)
    limits: Dict[str, List[float]] = field(default_factory=dict)
    coupling: Dict[str, str] = field(default_factory=dict)
    keypoints: Dict[str, str] = field(default_factory=dict)
    keypoint_offsets: Dict[str, List[float]] = field(default_factory=dict)
    limb_lengths: Dict[str, float] = field(default_factory=dict)
    ik: Dict[str, Any] = field(default_factory=dict)
    speed: float = 1.0  # at most this fraction of the generated speed (0.5: play everything twice as slow)
    feasibility: Dict[str, Any] = field(default_factory=dict)  # haul.robots.feasibility.DEFAULTS


@dataclass
class PlaybackConfig:
    name: Optional[str] = None


@dataclass
class DartPlaybackConfig(PlaybackConfig):
    """``playback=dart``: replay joint trajectories in DART (default: a free-standing robot)."""

    name: Optional[str] = "dart"
    mode: str = "standing"  # standing | fixed | kinematic
    time_step: float = 0.005
    actuator: str = "servo"  # servo | velocity
    gain: Optional[float] = None
    gravity: bool = True
    enforce_limits: bool = True
    limit_tolerance: float = 1e-3
    coupling: str = "command"  # command | mimic
    friction: float = 0.8
    settle: float = 0.25
    lead_in: float = 1.0
    fall_tilt_deg: float = 45.0
    fall_height_ratio: float = 0.5
    contact_height: float = 0.003
    stop_on_fall: bool = True
    render: bool = False
    render_size: List[int] = field(default_factory=lambda: [480, 480])
    max_frames: int = 60
    viewer_timeout: float = 120.0


@dataclass
class ModeConfig:
    name: str = "individual"  # individual | batch
    groups_per_subject: int = 2
    train_windows: List[int] = field(default_factory=list)  # individual mode: windows of these many frames of every training sample (every window_stride frames) are training samples of its class too: a model for task=stream, whose windows are parts of actions (e.g. [20, 30]: stream.live_window, stream.window); []: none
    window_stride: int = 5  # frames between the starts of those windows
    train_transitions: List[int] = field(default_factory=list)  # individual mode: windows of these many frames across the change from one training sample to the next of the same subject (a seeded random order), as training samples of the class they end in: a live window just after a change of action (e.g. [20]: stream.live_window); []: none
    transition_min: float = 0.3  # train_transitions: at least this fraction of such a window in the sample it ends in
    transition_stride: int = 2  # train_transitions: frames between such windows


@dataclass
class TaskConfig:
    name: str = "run"  # run | list | summary | classify | imitate | perform
    bic_ks: Optional[List[int]] = None  # task=run: report the mean BIC of the GMMs for each K


@dataclass
class TrajectoryConfig:
    """``trajectory``: motion-trajectory learning (per-class incremental GMMs, GMR, joints)."""

    enabled: bool = True
    K: int = 10  # components of each per-class feature model (independent of the classification encoder)
    reg_covar: float = 1e-4
    tol: float = 1e-3
    max_iter: int = 100
    init: str = "kmeans++"
    covariance: str = "paper"  # paper (Eq. 9) | total (law of total covariance)
    curve_demos: int = 12  # demos per class in the generalisation curves (the paper used 12)
    plot_features: int = 3  # features drawn in each GMR picture
    plot_classes: int = 3  # classes drawn (GMR picture and animated GIF); -1: all


@dataclass
class PerformConfig:
    """``perform``: task=perform plays exported motions on a NAO (haul.naoqi.client)."""

    address: Optional[str] = None  # tcp://IP:9559 (a bare IP gets NAOqi's port 9559)
    dry_run: bool = False  # check the files only; connect to nothing
    min_stiffness: float = 0.9  # every joint at least this stiff after wakeUp, else nothing moves
    max_acceleration: Optional[float] = None  # rad/s^2 for every joint when haul.robots has no ACCELERATION_LIMITS
    rest: bool = True  # ALMotion.rest() at the end (also after an error)
    timeout: float = 10.0  # s to connect


@dataclass
class HaulConfig:
    """The primary config.  ``dataset`` defaults to the embedded synthetic dataset;
    ``+dataset=NAME`` merges a packaged dataset option over it."""

    dataset: DatasetConfig = field(default_factory=DatasetConfig)
    skeleton: Any = MISSING
    features: Any = MISSING
    aligner: Any = MISSING
    encoder: Any = MISSING
    classifier: Any = MISSING
    robot: Any = MISSING
    playback: Any = MISSING
    mode: Any = MISSING
    task: Any = MISSING
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    perform: PerformConfig = field(default_factory=PerformConfig)
    stream: StreamConfig = field(default_factory=StreamConfig)
    seed: int = 0
    device: str = "cpu"
    threads: int = 1
    progress: bool = True
    model: Optional[str] = None  # task=classify: a model.pt from a run folder
    input: Optional[str] = None  # task=classify: a file or folder of recordings; task=perform: a run folder or *_naoqi.json
    action: Optional[str] = None  # task=imitate: only this class
    cache: bool = True  # reuse preprocessing and the trajectory/robot stages across runs (haul.pipeline.cache)
    cache_dir: Optional[str] = None  # null: outputs/.cache below the launch folder


#: ConfigStore entries: (group, name, node).  Group options extend ``<group>/<name>``.
SCHEMAS = [
    (None, "haul_schema", HaulConfig),
    ("dataset", "dataset_schema", DatasetConfig),
    ("skeleton", "skeleton_schema", SkeletonConfig),
    ("features", "features_schema", FeaturesConfig),
    ("features", "combined_schema", CombinedFeaturesConfig),
    ("aligner", "aligner_schema", AlignerConfig),
    ("encoder", "encoder_schema", EncoderBase),
    ("encoder", "gmm_schema", GMMEncoderConfig),
    ("encoder", "fisher_schema", FisherEncoderConfig),
    ("classifier", "classifier_schema", ClassifierBase),
    ("classifier", "svm_schema", SVMConfig),
    ("classifier", "linear_svm_schema", LinearSVMConfig),
    ("classifier", "fv_nbnn_schema", NBNNFusionConfig),
    ("robot", "robot_schema", RobotConfig),
    ("robot", "nao_schema", NaoConfig),
    ("playback", "playback_schema", PlaybackConfig),
    ("playback", "dart_schema", DartPlaybackConfig),
    ("mode", "mode_schema", ModeConfig),
    ("task", "task_schema", TaskConfig),
]


def register_configs() -> None:
    """Store the schemas in Hydra's ConfigStore (idempotent)."""
    from hydra.core.config_store import ConfigStore  # here: the dataclasses are the library's defaults too

    cs = ConfigStore.instance()
    for group, name, node in SCHEMAS:
        cs.store(group=group, name=name, node=node)
