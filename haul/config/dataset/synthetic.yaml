# The embedded synthetic dataset (also the default when no dataset is given).
defaults:
  - dataset_schema
  - _self_
name: synthetic
source: synthetic
root: null
classes: null
train_subjects: [1, 2, 3, 4]
test_subjects: [5, 6]
options:
  layout: kinect20
  n_subjects: 6
  n_reps: 5
