# The main job: load, preprocess, learn action labels and trajectories, the robot stage, the report page.
defaults:
  - task_schema
  - _self_
name: run
