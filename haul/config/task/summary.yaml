# Print the dataset summary (instances per class and subject, frames, missing frames).
defaults:
  - task_schema
  - _self_
name: summary
