# Label new recordings with a saved model: task=classify model=RUN_DIR/model.pt input=FILE_OR_DIR
# (give the recordings' format with +dataset=NAME; its root is replaced by input).
defaults:
  - task_schema
  - _self_
name: classify
