# HDM05 (Mueller et al., 2007), ASF/AMC MoCap at 120 Hz, the paper's 11 classes.
# Paper protocol: train bd, bk, dg; test mm, tr (held out: not in ../shared; use protocol=loso there).
defaults:
  - dataset_schema
  - _self_
name: hdm05
source: hdm05
root: ${oc.env:HAUL_DATA_DIR,data}/hdm05
classes: null
train_subjects: [bd, bk, dg]
test_subjects: [mm, tr]
min_frames: 8     # at 30 Hz; the shortest HDM05 take has 56 frames at 120 Hz
options:
  downsample: 4     # 120 Hz -> 30 Hz
