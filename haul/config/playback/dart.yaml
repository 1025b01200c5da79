# DART playback (haul.playback.dart.DartPlayback): replay the robot's joint trajectory in DART
# (dartpy 6.x) and report tracking error, limit violations, timing and (standing) balance under
# `robot` in metrics.json.  E.g.  robot=nao playback=dart playback.mode=fixed
defaults:
  - dart_schema
  - _self_
name: dart
mode: standing          # standing (floating base on a ground plane) | fixed (torso welded) | kinematic (setPositions per frame)
time_step: 0.005        # simulation step upper bound, s (reduced to a whole number of steps per frame)
actuator: servo         # servo (force-limited velocity servo, DART limit constraints) | velocity (ideal)
gain: null              # position-error gain of the velocity command, 1/s (null: 1 / time step)
gravity: true           # gravity along the world's -z
enforce_limits: true    # keep every joint within its limits
limit_tolerance: 0.001  # rad beyond a limit that a reached position may be before it counts as a violation
coupling: command       # URDF <mimic> followers (RHipYawPitch): command (driven to the leader's target) | mimic (DART's)
friction: 0.8           # standing: friction coefficient of the feet and the ground
settle: 0.25            # standing: s in the neutral stance before the motion
lead_in: 1.0            # standing: s from the stance to the first frame (the exported files give NAOqi 1 s)
fall_tilt_deg: 45.0     # standing: a torso tilt beyond this is a fall
fall_height_ratio: 0.5  # standing: the pelvis below this fraction of its start height is a fall
contact_height: 0.003   # standing: m above the ground within which a sole corner touches it (foot slip)
stop_on_fall: true      # standing: stop simulating at a fall
render: false           # write robot/<class>_dart.gif (DART's viewer under a display such as xvfb-run, else matplotlib)
render_size: [480, 480] # viewer window, pixels
max_frames: 60          # most frames in the GIF
viewer_timeout: 120.0   # s before falling back to matplotlib
