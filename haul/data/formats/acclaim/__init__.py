"""Acclaim ASF/AMC motion capture files: parsing and forward kinematics.

An Acclaim skeleton (``.asf``) describes bones by a rest-pose ``direction`` and ``length``, a local
coordinate frame (``axis``) and the rotational degrees of freedom (``dof``) that the motion file
(``.amc``) animates.  :func:`parse_asf` and :func:`parse_amc` read the two files;
:func:`forward_kinematics` turns them into joint positions in the ``mocap31`` joint order
(``root`` followed by the 30 bones; a joint named after a bone is that bone's end point), in metres
and in haul's canonical right-handed world frame with z up.

Forward kinematics follows the Acclaim convention.  For every bone, with ``C`` the rotation given
by its ``axis`` and ``M`` the rotation given by its dof values in the current frame::

    L_bone = L_parent . C . M . C^-1
    end_bone = end_parent + L_bone . (direction * length)

Euler angles are applied in the order they are written: ``axis a b c XYZ`` and ``dof rx ry rz``
both give ``Rz . Ry . Rx`` (X first).  The root's rest frame comes from ``:root orientation``
(in the ``axis`` order) and its motion from the ``RX RY RZ`` entries of ``order``; its position is
``TX TY TZ`` plus ``:root position``.  ASF is y up; positions are returned as ``(x, -z, y)``,
a proper rotation that makes z point up.

Lengths are converted to metres with ``0.0254 / units.length`` (ASF lengths are inches divided
by the ``length`` factor): ``0.45`` gives 0.056444 m per unit, as CMU documents.

Modules: :mod:`.asf` (skeletons), :mod:`.amc` (motions), :mod:`.kinematics` and
:mod:`.rotations`.
"""
from haul.data.formats.acclaim.amc import AmcMotion, parse_amc
from haul.data.formats.acclaim.asf import INCH, AsfBone, AsfRoot, AsfSkeleton, AsfUnits, parse_asf
from haul.data.formats.acclaim.kinematics import Y_UP_TO_Z_UP, forward_kinematics
from haul.data.formats.acclaim.rotations import axis_rotation, euler_matrix

__all__ = [
    "INCH", "Y_UP_TO_Z_UP", "AmcMotion", "AsfBone", "AsfRoot", "AsfSkeleton", "AsfUnits", "axis_rotation",
    "euler_matrix", "forward_kinematics", "parse_amc", "parse_asf",
]
