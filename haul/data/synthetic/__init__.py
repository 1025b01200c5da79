"""The embedded synthetic skeleton dataset: a kinematic human performing daily and whole-body activities.

This is haul's default data, generated on the fly and fully deterministic.  A rigid-bone
human body (per-subject height 1.5-1.95 m and proportions varying by a few percent) is
animated by smooth joint-angle curves: minimum-jerk transitions between the key poses of
each activity plus smooth periodic components (waving, typing, marching, jumping jacks) and
a little postural sway.  Forward kinematics gives the joint positions of the 31-joint MoCap
(Acclaim ASF) layout ``mocap31`` or of the Kinect SDK 20-joint layout ``kinect20``.  The body
stands on the floor (z up): the pelvis height follows from the legs so that the lowest
foot point touches the floor, and planted feet stay flat and fixed (two-link leg inverse
kinematics) while the pelvis moves (sitting puts the pelvis on a virtual chair at knee height).

Each subject has a way of performing each activity (offsets and gains of the moving joints),
and per instance the speed (1.5-3 s), amplitude, timing of the key poses, small posture
offsets, the world position (within 3 m of the origin) and the heading (any) vary, all drawn
from :class:`numpy.random.Generator` s seeded by ``(seed, subject[, take, label])``; the
``variability`` option scales the style and posture spreads.  A sensor model adds Gaussian
noise (Kinect about 1 cm, MoCap about 2 mm) and, for Kinect, short bursts of dropped
(all-zero) frames that go through the same gap filling as real data
(:func:`haul.data.gaps.clean_sequence`).

Entry points: :data:`ACTIVITIES`, :func:`generate` for one instance and
:class:`SyntheticSource` (registry name ``synthetic``) for a whole dataset.
"""
from __future__ import annotations

from haul.data.synthetic.constants import (  # noqa: F401
    DEFAULT_DROP_RATE,
    DEFAULT_NOISE,
    LAYOUTS,
    REVERSAL_PAIRS,
    SIMILAR_PAIRS,
)
from haul.data.synthetic.dofs import (  # noqa: F401
    DOFS,
)
from haul.data.synthetic.activities import (  # noqa: F401
    ACTIVITIES,
    ACTIVITY_SPECS,
    Activity,
    Osc,
)
from haul.data.synthetic.body import (  # noqa: F401
    Body,
    subject_body,
)
from haul.data.synthetic.angles import (  # noqa: F401
    INSTANCE_DEG,
    INSTANCE_FRAC,
    STYLE_DEG,
    STYLE_FRAC,
    STYLE_GAIN,
    activity_style,
    joint_angles,
)
from haul.data.synthetic.kinematics import (  # noqa: F401
    forward_kinematics,
)
from haul.data.synthetic.instance import (  # noqa: F401
    CleanFn,
    generate,
    parse_virtual_path,
    simulate,
    virtual_path,
)
from haul.data.synthetic.source import (  # noqa: F401
    SyntheticSource,
    register,
)

