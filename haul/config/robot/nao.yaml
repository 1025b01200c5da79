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
# published joint limits, radians: [lower, upper], converted exactly from the published degrees
# (haul.robots.nao_description.LIMITS_DEG; the hands are openings 0..1)
limits:
  HeadYaw: [-2.0856684561332237, 2.0856684561332237]  # [-119.5, 119.5] deg
  HeadPitch: [-0.6719517620178169, 0.5148721293383273]  # [-38.5, 29.5] deg
  LShoulderPitch: [-2.0856684561332237, 2.0856684561332237]  # [-119.5, 119.5] deg
  LShoulderRoll: [-0.3141592653589793, 1.3264502315156905]  # [-18, 76] deg
  LElbowYaw: [-2.0856684561332237, 2.0856684561332237]  # [-119.5, 119.5] deg
  LElbowRoll: [-1.5446163880149817, -0.03490658503988659]  # [-88.5, -2] deg
  LWristYaw: [-1.8238690683340744, 1.8238690683340744]  # [-104.5, 104.5] deg
  LHand: [0.0, 1.0]  # opening
  LHipYawPitch: [-1.145285055158679, 0.7407177345463934]  # [-65.62, 42.44] deg
  LHipRoll: [-0.3794345793835672, 0.7904596182282319]  # [-21.74, 45.29] deg
  LHipPitch: [-1.53588974175501, 0.4839798015780276]  # [-88, 27.73] deg
  LKneePitch: [-0.09232791743050003, 2.1125465266139365]  # [-5.29, 121.04] deg
  LAnklePitch: [-1.1894418852341357, 0.9225810426042026]  # [-68.15, 52.86] deg
  LAnkleRoll: [-0.3977605365295077, 0.7689920684287016]  # [-22.79, 44.06] deg
  RHipYawPitch: [-1.145285055158679, 0.7407177345463934]  # [-65.62, 42.44] deg
  RHipRoll: [-0.7904596182282319, 0.3794345793835672]  # [-45.29, 21.74] deg
  RHipPitch: [-1.53588974175501, 0.4839798015780276]  # [-88, 27.73] deg
  RKneePitch: [-0.09232791743050003, 2.1125465266139365]  # [-5.29, 121.04] deg
  RAnklePitch: [-1.1863002925805457, 0.9320058205649719]  # [-67.97, 53.4] deg
  RAnkleRoll: [-0.7689920684287016, 0.3977605365295077]  # [-44.06, 22.79] deg
  RShoulderPitch: [-2.0856684561332237, 2.0856684561332237]  # [-119.5, 119.5] deg
  RShoulderRoll: [-1.3264502315156905, 0.3141592653589793]  # [-76, 18] deg
  RElbowYaw: [-2.0856684561332237, 2.0856684561332237]  # [-119.5, 119.5] deg
  RElbowRoll: [0.03490658503988659, 1.5446163880149817]  # [2, 88.5] deg
  RWristYaw: [-1.8238690683340744, 1.8238690683340744]  # [-104.5, 104.5] deg
  RHand: [0.0, 1.0]  # opening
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
  smooth_weight: 1.0e-3   # smoothness over frames, m^2 per rad^2 of joint change (damps singular passages)
  prior_weight: 1.0e-6    # pull towards the geometric solution, m^2 per rad^2
  damping: 1.0e-5         # Levenberg-Marquardt damping
  feet: ground            # soles parallel to: ground | torso
  hand: 0.0               # LHand/RHand (0 closed .. 1 open)
  keypoints: [head, elbow_l, wrist_l, elbow_r, wrist_r, knee_l, ankle_l, knee_r, ankle_r]
  keypoint_weights: {}    # keypoint: weight (default 1)
  head_yaw: zero          # zero: HeadYaw 0, HeadPitch from the neck-head line (no branch flips) | free: refined
  continuity: 1.0         # geometric mapping over time: undefined angles (straight-arm elbow yaw, sideways-arm
                          # shoulder pitch) held, nearest limit kept without switching (0: each frame on its own)
  smooth_solve: exact     # exact: smoothness solved over all frames at once (banded) | jacobi: frame by frame
  max_step: 0.2           # trust region: at most this many radians per joint per iteration (0: none)
  max_jump: 0.3           # a change between frames above this (rad) gets a higher smoothness there, spreading it (0: off)
# a real, standing NAO (haul.robots.feasibility): feet planted with the CoM over the support,
# no self-collision, retimed (toppra) within the URDF velocity limits and the acceleration limits
# a_max = accel_fraction * effort / I_max; never faster than `speed` x the generated timing
speed: 1.0                # 0.5: play everything at most half as fast
feasibility:
  enabled: true           # false: export the IK as it is (the checks are still reported)
  balance: true           # feet planted, CoM over the support polygon
  collision: true         # correct self-collisions (arms and head; a lifted leg)
  retime: true            # retime under velocity and acceleration limits
  com_margin_m: 0.01      # required distance of the CoM projection to the support polygon's edges
  collision_margin_m: 0.01  # clearance the collision correction aims for
  accel_fraction: 0.5     # a_max = accel_fraction * effort / I_max (capped at velocity / 0.1 s)
  max_tilt_deg: 35.0      # torso tilt played with the feet planted (more is scaled down, flagged)
  smooth_frames: 1.5      # Gaussian low-pass (sigma, frames) of the IK angles first (0: none)
  airborne_classes: [hop, jump]  # class names meaning the feet leave the ground: both feet stay planted, flagged
  report_before: true     # also check the IK output as it came (the report's "before" counts)
  reference_urdf: ""      # limits checked against ("": $HAUL_SHARED/reference/nao/nao_V50_core_nomesh.urdf if present)
