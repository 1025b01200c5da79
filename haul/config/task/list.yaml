# Print every registered component per registry, plugins included.
defaults:
  - task_schema
  - _self_
name: list
