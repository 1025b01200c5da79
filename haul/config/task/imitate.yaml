# Learn each class's motion trajectory incrementally and generate it (all classes, or action=NAME);
# model=RUN_DIR/trajectories.pt reuses learned models instead of learning again.
defaults:
  - task_schema
  - _self_
name: imitate
