# Label one long recording window by window: task=stream model=RUN_DIR/model.pt input=FILE
# (a model of an encoder=fisher classifier=linear_svm run; window/hop under stream.*), or a live
# stream of frames on standard input with input=- (one per line; stream.skeleton names the joints).
defaults:
  - task_schema
  - _self_
name: stream
