# The main job: load, normalise, summarise and every later stage that exists.
defaults:
  - task_schema
  - _self_
name: run
