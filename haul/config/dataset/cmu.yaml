# CMU Graphics Lab motions (ASF/AMC, 120 Hz): unlabelled, for parsing and trajectory learning.
defaults:
  - dataset_schema
  - _self_
name: cmu
source: cmu
root: ${oc.env:HAUL_DATA_DIR,data}/cmu-mocap
classes: null
train_subjects: null
test_subjects: null
options:
  downsample: 4     # 120 Hz -> 30 Hz
