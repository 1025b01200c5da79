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
  fps: 30.0
  seed: 0           # the data's own seed (the model's is the top-level seed)
  noise: null       # metres; null = layout default (kinect20 1 cm, mocap31 2 mm)
  drop_rate: null   # dropped-frame rate; null = layout default (kinect20 0.02, mocap31 0)
  variability: 1.0  # scales style and per-take variation (harder data above 1)
