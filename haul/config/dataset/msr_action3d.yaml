# MSR Action3D (Li et al., CVPR-W 2010): aXX_sYY_eZZ_skeleton3D.txt, 20 joints in its own order.
# Cross-subject protocol: train 1,3,5,7,9, test 2,4,6,8,10.
defaults:
  - dataset_schema
  - _self_
name: msr_action3d
source: msr_action3d
root: ${oc.env:HAUL_DATA_DIR,data}/msr-action3d
classes: null
train_subjects: [1, 3, 5, 7, 9]
test_subjects: [2, 4, 6, 8, 10]
min_frames: 8    # 5 short but real sequences survive; only the all-zero a13_s09_e02 is dropped
options: {}
