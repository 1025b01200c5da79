# No robot embodiment: the robot stage is skipped.
defaults:
  - robot_schema
  - _self_
name: null
