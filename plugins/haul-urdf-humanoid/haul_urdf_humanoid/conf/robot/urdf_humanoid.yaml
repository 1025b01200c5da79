# Generic URDF humanoid (haul-urdf-humanoid plugin: haul_urdf_humanoid.robot.UrdfHumanoid).
#   python -m haul robot=urdf_humanoid robot.urdf=path/to/robot.urdf robot.keypoints.head=Head
# Keys not listed here are added with a leading +, e.g. +robot.limits.l_knee=[0.0,2.0]
name: urdf_humanoid
# path to the .urdf file (relative to the working directory); required
urdf: ???
# frame of the keypoints and IK targets; null: the URDF's root link
base_link: null
# shared-skeleton joint: URDF link whose origin (plus keypoint_offsets) is the keypoint.
# root, spine, neck and head may be null (root: mid-hips, neck: mid-shoulders,
# spine: mid root-neck, head: at the neck); the limb joints are required
keypoints:
  root: pelvis
  spine: torso
  neck: neck
  head: head
  shoulder_l: l_upper_arm
  elbow_l: l_forearm
  wrist_l: l_hand
  shoulder_r: r_upper_arm
  elbow_r: r_forearm
  wrist_r: r_hand
  hip_l: l_thigh
  knee_l: l_shin
  ankle_l: l_foot
  hip_r: r_thigh
  knee_r: r_shin
  ankle_r: r_foot
# shared joint: [x, y, z] in its link's frame, metres (others: the link origin)
keypoint_offsets: {}
# joints of the joint-angle vectors, in order; null: every movable joint in URDF order
joints: null
# joint: [lower, upper] overriding (or supplying) the URDF's limits
limits: {}
# IK: scale the human to the robot's limb lengths, then batched projected Gauss-Newton
iterations: 50          # Gauss-Newton iterations
smooth_weight: 1.0e-4   # per rad^2 of joint change between frames (m^2 / rad^2)
prior_weight: 0.0       # pull towards the warm start
damping: 1.0e-4         # Levenberg-Marquardt damping
init: zeros             # warm start: zeros (batched) | previous (frame by frame from the last frame)
restarts: 4             # further warm starts (fixed pseudo-random poses); best per frame
tol: 1.0e-5             # stop when the largest step is below this (radians)
ik_keypoints: null      # keypoints matched; null: every mapped keypoint a joint moves
keypoint_weights: {}    # keypoint: weight (default 1)
