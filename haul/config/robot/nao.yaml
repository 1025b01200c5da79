# NAO H25 V5 (haul.robots.nao.NaoRobot): haul's own model from published dimensions and limits.
# Every key mirrors a default of haul/robots/nao.py; override any of them, e.g.
#   robot=nao robot.ik.iterations=20 robot.ik.feet=torso
defaults:
  - nao_schema
  - _self_
name: nao
# joint-angle vectors follow this order (NAOqi's "Body" order); joints left out are held at 0
joints: [HeadYaw, HeadPitch,
         LShoulderPitch, LShoulderRoll, LElbowYaw, LElbowRoll, LWristYaw, LHand,
         LHipYawPitch, LHipRoll, LHipPitch, LKneePitch, LAnklePitch, LAnkleRoll,
         RHipYawPitch, RHipRoll, RHipPitch, RKneePitch, RAnklePitch, RAnkleRoll,
         RShoulderPitch, RShoulderRoll, RElbowYaw, RElbowRoll, RWristYaw, RHand]
# published joint limits, radians: [lower, upper]
limits:
  HeadYaw: [-2.0857, 2.0857]
  HeadPitch: [-0.672, 0.5149]
  LShoulderPitch: [-2.0857, 2.0857]
  LShoulderRoll: [-0.3142, 1.3265]
  LElbowYaw: [-2.0857, 2.0857]
  LElbowRoll: [-1.5446, -0.0349]
  LWristYaw: [-1.8239, 1.8239]
  LHand: [0.0, 1.0]
  LHipYawPitch: [-1.1453, 0.7407]
  LHipRoll: [-0.3794, 0.7905]
  LHipPitch: [-1.5359, 0.484]
  LKneePitch: [-0.0923, 2.1126]
  LAnklePitch: [-1.1894, 0.9226]
  LAnkleRoll: [-0.3978, 0.769]
  RHipYawPitch: [-1.1453, 0.7407]
  RHipRoll: [-0.7905, 0.3794]
  RHipPitch: [-1.5359, 0.484]
  RKneePitch: [-0.0923, 2.1126]
  RAnklePitch: [-1.1864, 0.932]
  RAnkleRoll: [-0.769, 0.3978]
  RShoulderPitch: [-2.0857, 2.0857]
  RShoulderRoll: [-1.3265, 0.3142]
  RElbowYaw: [-2.0857, 2.0857]
  RElbowRoll: [0.0349, 1.5446]
  RWristYaw: [-1.8239, 1.8239]
  RHand: [0.0, 1.0]
# follower: leader (one motor drives both HipYawPitch joints)
coupling:
  RHipYawPitch: LHipYawPitch
# shared-skeleton joint: robot link carrying the keypoint
keypoints:
  root: torso
  spine: torso
  neck: Neck
  head: Head
  shoulder_l: LShoulder
  elbow_l: LElbow
  wrist_l: l_wrist
  shoulder_r: RShoulder
  elbow_r: RElbow
  wrist_r: r_wrist
  hip_l: LHip
  knee_l: LTibia
  ankle_l: l_ankle
  hip_r: RHip
  knee_r: RTibia
  ankle_r: r_ankle
# keypoint position in its link's frame, metres (others: the link origin)
keypoint_offsets:
  root: [0.0, 0.0, -0.085]
  head: [0.0, 0.0, 0.06364]
# robot bone lengths along the shared skeleton, metres, named by the bone's child joint
# (checked against the model: a mismatch over 1 mm is a config error)
limb_lengths:
  spine: 0.085
  neck: 0.1265
  head: 0.06364
  shoulder_l: 0.10152
  elbow_l: 0.106066
  wrist_l: 0.05595
  shoulder_r: 0.10152
  elbow_r: 0.106066
  wrist_r: 0.05595
  hip_l: 0.05
  knee_l: 0.1
  ankle_l: 0.1029
  hip_r: 0.05
  knee_r: 0.1
  ankle_r: 0.1029
# inverse kinematics: geometric mapping (Eqs. 10-11), then Gauss-Newton refinement
ik:
  iterations: 10          # refinement iterations (0: geometric mapping only)
  smooth_weight: 1.0e-4   # smoothness over frames, m^2 per rad^2 of joint change
  prior_weight: 1.0e-6    # pull towards the geometric solution, m^2 per rad^2
  damping: 1.0e-5         # Levenberg-Marquardt damping
  feet: ground            # soles parallel to: ground | torso
  hand: 0.0               # LHand/RHand (0 closed .. 1 open)
  keypoints: [head, elbow_l, wrist_l, elbow_r, wrist_r, knee_l, ankle_l, knee_r, ankle_r]
  keypoint_weights: {}    # keypoint: weight (default 1)
