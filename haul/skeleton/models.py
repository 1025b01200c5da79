"""Skeleton models: joint names and parent structure of every layout haul reads or writes.

A model is data, not behaviour: sources say which model their records follow, and
:mod:`haul.skeleton.shared` maps any model onto the shared skeleton.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, Mapping, Sequence, Tuple, Union

import numpy as np


@dataclass(frozen=True)
class SkeletonModel:
    """Joint names and a parent index per joint (-1 for the root).

    Parameters
    ----------
    name : str
        Registry name.
    joints : tuple of str, length J
        Joint names in the order of the position arrays, ``(T, J, 3)``.
    parents : tuple of int, length J
        Index of each joint's parent; exactly one root (-1).
    shared_map : mapping, optional
        For each shared-skeleton joint, the source joint name, or a tuple of names whose
        mean is used.  Empty for the shared skeleton itself.
    """

    name: str
    joints: Tuple[str, ...]
    parents: Tuple[int, ...]
    shared_map: Mapping[str, Union[str, Tuple[str, ...]]] = None  # type: ignore[assignment]

    def __post_init__(self) -> None:
        if len(self.joints) != len(self.parents):
            raise ValueError(f"skeleton {self.name}: {len(self.joints)} joints but {len(self.parents)} parents")
        if len(set(self.joints)) != len(self.joints):
            raise ValueError(f"skeleton {self.name}: duplicate joint names")
        if sum(p < 0 for p in self.parents) != 1:
            raise ValueError(f"skeleton {self.name}: exactly one root expected")
        for j, p in enumerate(self.parents):
            if p >= len(self.joints) or p == j:
                raise ValueError(f"skeleton {self.name}: joint {self.joints[j]} has invalid parent {p}")
        if self.shared_map is None:
            object.__setattr__(self, "shared_map", {})

    @property
    def n_joints(self) -> int:
        return len(self.joints)

    def index(self, joint: str) -> int:
        try:
            return self.joints.index(joint)
        except ValueError:
            raise KeyError(f"skeleton {self.name} has no joint {joint!r}; joints: {', '.join(self.joints)}") from None

    def bones(self) -> np.ndarray:
        """Parent-child index pairs, shape (J - 1, 2)."""
        return np.array([(p, j) for j, p in enumerate(self.parents) if p >= 0], dtype=np.int64)

    def bone_lengths(self, positions: np.ndarray) -> np.ndarray:
        """Bone lengths per frame.

        Parameters
        ----------
        positions : ndarray, shape (..., J, 3)

        Returns
        -------
        lengths : ndarray, shape (..., J - 1)
            In the order of :meth:`bones`.
        """
        b = self.bones()
        return np.linalg.norm(positions[..., b[:, 1], :] - positions[..., b[:, 0], :], axis=-1)


def _model(name: str, joints: Sequence[str], parent_names: Dict[str, str], shared_map=None) -> SkeletonModel:
    joints = tuple(joints)
    parents = tuple(joints.index(parent_names[j]) if parent_names.get(j) else -1 for j in joints)
    return SkeletonModel(name, joints, parents, shared_map or {})


# --- the shared skeleton of the paper's Fig. 3(d): joints common to Kinect, MoCap and NAO ---------
SHARED_PARENTS = {
    "root": "",
    "spine": "root",
    "neck": "spine",
    "head": "neck",
    "shoulder_l": "neck",
    "elbow_l": "shoulder_l",
    "wrist_l": "elbow_l",
    "shoulder_r": "neck",
    "elbow_r": "shoulder_r",
    "wrist_r": "elbow_r",
    "hip_l": "root",
    "knee_l": "hip_l",
    "ankle_l": "knee_l",
    "hip_r": "root",
    "knee_r": "hip_r",
    "ankle_r": "knee_r",
}
SHARED = _model("shared", list(SHARED_PARENTS), SHARED_PARENTS)

# --- Kinect SDK 20-joint order (MSR Daily Activity 3D, UTKinect) ----------------------------------
KINECT_PARENTS = {
    "hip_center": "",
    "spine": "hip_center",
    "shoulder_center": "spine",
    "head": "shoulder_center",
    "shoulder_left": "shoulder_center",
    "elbow_left": "shoulder_left",
    "wrist_left": "elbow_left",
    "hand_left": "wrist_left",
    "shoulder_right": "shoulder_center",
    "elbow_right": "shoulder_right",
    "wrist_right": "elbow_right",
    "hand_right": "wrist_right",
    "hip_left": "hip_center",
    "knee_left": "hip_left",
    "ankle_left": "knee_left",
    "foot_left": "ankle_left",
    "hip_right": "hip_center",
    "knee_right": "hip_right",
    "ankle_right": "knee_right",
    "foot_right": "ankle_right",
}
KINECT_TO_SHARED = {
    "root": "hip_center",
    "spine": "spine",
    "neck": "shoulder_center",
    "head": "head",
    "shoulder_l": "shoulder_left",
    "elbow_l": "elbow_left",
    "wrist_l": "wrist_left",
    "shoulder_r": "shoulder_right",
    "elbow_r": "elbow_right",
    "wrist_r": "wrist_right",
    "hip_l": "hip_left",
    "knee_l": "knee_left",
    "ankle_l": "ankle_left",
    "hip_r": "hip_right",
    "knee_r": "knee_right",
    "ankle_r": "ankle_right",
}
KINECT20 = _model("kinect20", list(KINECT_PARENTS), KINECT_PARENTS, KINECT_TO_SHARED)

# --- MSR Action3D's own order of the same 20 Kinect joints ------------------------------------------
MSR_ACTION3D_ORDER = (
    "shoulder_left", "shoulder_right", "shoulder_center", "spine", "hip_left", "hip_right",
    "hip_center", "elbow_left", "elbow_right", "wrist_left", "wrist_right", "hand_left",
    "hand_right", "knee_left", "knee_right", "ankle_left", "ankle_right", "foot_left",
    "foot_right", "head",
)
MSR_ACTION3D = _model("msr_action3d20", MSR_ACTION3D_ORDER, KINECT_PARENTS, KINECT_TO_SHARED)

# --- Kinect v2 (Kinect for Windows SDK 2.0 ``JointType``, also NTU RGB+D), 25 joints ------------------
# The 20 joints of the first Kinect, renamed (spine_base = hip_center, spine_mid = spine,
# spine_shoulder = shoulder_center), plus the neck proper and the hand tips and thumbs.
KINECT_V2_PARENTS = {
    "spine_base": "", "spine_mid": "spine_base", "neck": "spine_shoulder", "head": "neck",
    "shoulder_left": "spine_shoulder", "elbow_left": "shoulder_left", "wrist_left": "elbow_left",
    "hand_left": "wrist_left",
    "shoulder_right": "spine_shoulder", "elbow_right": "shoulder_right", "wrist_right": "elbow_right",
    "hand_right": "wrist_right",
    "hip_left": "spine_base", "knee_left": "hip_left", "ankle_left": "knee_left", "foot_left": "ankle_left",
    "hip_right": "spine_base", "knee_right": "hip_right", "ankle_right": "knee_right", "foot_right": "ankle_right",
    "spine_shoulder": "spine_mid", "hand_tip_left": "hand_left", "thumb_left": "wrist_left",
    "hand_tip_right": "hand_right", "thumb_right": "wrist_right",
}
KINECT_V2_TO_SHARED = {**KINECT_TO_SHARED, "root": "spine_base", "spine": "spine_mid", "neck": "spine_shoulder"}
KINECT25 = _model("kinect25", list(KINECT_V2_PARENTS), KINECT_V2_PARENTS, KINECT_V2_TO_SHARED)

# --- Azure Kinect Body Tracking SDK (``k4abt_joint_id_t``), 32 joints; the shared neck is its neck ----
AZURE_KINECT_PARENTS = {
    "pelvis": "", "spine_navel": "pelvis", "spine_chest": "spine_navel", "neck": "spine_chest",
    "clavicle_left": "spine_chest", "shoulder_left": "clavicle_left", "elbow_left": "shoulder_left",
    "wrist_left": "elbow_left", "hand_left": "wrist_left", "hand_tip_left": "hand_left", "thumb_left": "wrist_left",
    "clavicle_right": "spine_chest", "shoulder_right": "clavicle_right", "elbow_right": "shoulder_right",
    "wrist_right": "elbow_right", "hand_right": "wrist_right", "hand_tip_right": "hand_right",
    "thumb_right": "wrist_right",
    "hip_left": "pelvis", "knee_left": "hip_left", "ankle_left": "knee_left", "foot_left": "ankle_left",
    "hip_right": "pelvis", "knee_right": "hip_right", "ankle_right": "knee_right", "foot_right": "ankle_right",
    "head": "neck", "nose": "head", "eye_left": "head", "ear_left": "head", "eye_right": "head", "ear_right": "head",
}
AZURE_KINECT_TO_SHARED = {**KINECT_TO_SHARED, "root": "pelvis", "spine": "spine_navel", "neck": "neck"}
AZURE32 = _model("azure_kinect32", list(AZURE_KINECT_PARENTS), AZURE_KINECT_PARENTS, AZURE_KINECT_TO_SHARED)

# --- Acclaim ASF bones of HDM05 and CMU (31 joints with the root) -------------------------------
# A joint named after a bone is the bone's end point (e.g. ``lfemur`` = left knee).
MOCAP_PARENTS = {
    "root": "",
    "lhipjoint": "root", "lfemur": "lhipjoint", "ltibia": "lfemur", "lfoot": "ltibia", "ltoes": "lfoot",
    "rhipjoint": "root", "rfemur": "rhipjoint", "rtibia": "rfemur", "rfoot": "rtibia", "rtoes": "rfoot",
    "lowerback": "root", "upperback": "lowerback", "thorax": "upperback",
    "lowerneck": "thorax", "upperneck": "lowerneck", "head": "upperneck",
    "lclavicle": "thorax", "lhumerus": "lclavicle", "lradius": "lhumerus", "lwrist": "lradius",
    "lhand": "lwrist", "lfingers": "lhand", "lthumb": "lwrist",
    "rclavicle": "thorax", "rhumerus": "rclavicle", "rradius": "rhumerus", "rwrist": "rradius",
    "rhand": "rwrist", "rfingers": "rhand", "rthumb": "rwrist",
}
MOCAP_TO_SHARED = {
    "root": "root",
    "spine": "upperback",
    "neck": "thorax",
    "head": ("upperneck", "head"),  # centre of the head, as Kinect reports it
    "shoulder_l": "lclavicle",
    "elbow_l": "lhumerus",
    "wrist_l": "lradius",
    "shoulder_r": "rclavicle",
    "elbow_r": "rhumerus",
    "wrist_r": "rradius",
    "hip_l": "lhipjoint",
    "knee_l": "lfemur",
    "ankle_l": "ltibia",
    "hip_r": "rhipjoint",
    "knee_r": "rfemur",
    "ankle_r": "rtibia",
}
MOCAP31 = _model("mocap31", list(MOCAP_PARENTS), MOCAP_PARENTS, MOCAP_TO_SHARED)

MODELS: Dict[str, SkeletonModel] = {m.name: m for m in (SHARED, KINECT20, MSR_ACTION3D, KINECT25, AZURE32, MOCAP31)}

#: where each layout comes from (the registry's one-line docs, ``task=list``)
_SOURCES = {
    "shared": "the shared skeleton of the paper's Fig. 3(d), the joints Kinect, MoCap and NAO have in common",
    "kinect20": "Kinect v1 SDK order (MSR Daily Activity 3D, UTKinect)",
    "msr_action3d20": "MSR Action3D's own order of the Kinect v1 joints",
    "kinect25": "Kinect v2 SDK JointType order (as in NTU RGB+D)",
    "azure_kinect32": "Azure Kinect Body Tracking SDK order (k4abt_joint_id_t)",
    "mocap31": "Acclaim ASF bones with the root (HDM05, CMU)",
}


def register(reg) -> None:
    """Add the built-in skeleton models to ``reg.skeletons``."""
    for m in MODELS.values():
        reg.skeletons.add(m.name, m, doc=f"{m.n_joints} joints: {_SOURCES[m.name]}")
