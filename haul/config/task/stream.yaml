# Label one long recording window by window: task=stream model=RUN_DIR/model.pt input=FILE
# (a model of an encoder=fisher classifier=linear_svm run; window/hop under stream.*).
defaults:
  - task_schema
  - _self_
name: stream
