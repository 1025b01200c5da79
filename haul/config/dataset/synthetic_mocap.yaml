# The synthetic dataset in the 31-joint MoCap (ASF) layout.
defaults:
  - dataset_schema
  - _self_
name: synthetic_mocap
source: synthetic
root: null
classes: null
train_subjects: [1, 2, 3, 4]
test_subjects: [5, 6]
options:
  layout: mocap31
  n_subjects: 6
  n_reps: 5
