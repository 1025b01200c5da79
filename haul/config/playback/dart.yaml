# DART playback (haul.playback.dart.DartPlayback): replay the robot's joint trajectory in DART
# (dartpy 6.x), torso welded to the world; report tracking error, limit violations and timing
# under `robot` in metrics.json.  E.g.  robot=nao playback=dart playback.mode=kinematic
defaults:
  - dart_schema
  - _self_
name: dart
mode: velocity          # velocity (velocity-commanded actuators stepping a World) | kinematic (setPositions per frame)
time_step: 0.005        # simulation step upper bound, s (reduced to a whole number of steps per frame)
fixed_torso: true       # weld the torso to the world (false: DART's floating base)
actuator: servo         # velocity mode: servo (force-limited velocity servo, DART limit constraints) | velocity (ideal)
gain: null              # position-error gain of the velocity command, 1/s (null: 1 / time step)
gravity: true           # velocity mode: gravity along the torso's -z
enforce_limits: true    # keep every joint within its limits
limit_tolerance: 0.001  # rad beyond a limit that a reached position may be before it counts as a violation
coupling: command       # URDF <mimic> followers (RHipYawPitch): command (driven to the leader's target) | mimic (DART's)
render: false           # write an animated GIF (DART's viewer under a display such as xvfb-run, else matplotlib)
render_size: [480, 480] # viewer window, pixels
max_frames: 60          # most frames in the GIF
viewer_timeout: 120.0   # s before falling back to matplotlib
