# MSR Action3D (Li et al., CVPR-W 2010): aXX_sYY_eZZ_skeleton3D.txt, 20 joints in its own order.
# Cross-subject protocol: train 1,3,5,7,9, test 2,4,6,8,10.
# All 20 actions: 55.6 % with the default pipeline; 81.5 % with the configuration chosen by
# leave-one-subject-out CV on the training subjects (experiments/msr_action3d_cv.py):
#   features=combined encoder.reg_covar=0.01 'encoder.representation=[means,priors,covariances]'
#   classifier.C=1000 classifier.gamma=5.882352941176471e-07   (= 0.003 / R, R = 5100)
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
