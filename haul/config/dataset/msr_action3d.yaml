# MSR Action3D (Li et al., CVPR-W 2010): aXX_sYY_eZZ_skeleton3D.txt, 20 joints in its own order.
# Cross-subject protocol: train 1,3,5,7,9, test 2,4,6,8,10.
# Kinect data: this dataset brings its own feature set and classifier, both chosen by
# leave-one-subject-out over the training subjects 1,3,5,7,9 only (the README's recognition
# table): features=combined_arms (experiments/msr_action3d_fisher_explore.py) and
# classifier=fv_nbnn (experiments/msr_action3d_nbnn_fusion.py; 93.8 % against 91.1 % for
# linear_svm).  On the command line features=... / classifier=... still choose others.
# The paper's method on this data: encoder=gmm classifier=svm (experiments/msr_action3d_cv.py).
defaults:
  - dataset_schema
  - override /features@_global_.features: combined_arms
  - override /classifier@_global_.classifier: fv_nbnn
  - _self_
name: msr_action3d
source: msr_action3d
root: ${oc.env:HAUL_DATA_DIR,data}/msr-action3d
classes: null
train_subjects: [1, 3, 5, 7, 9]
test_subjects: [2, 4, 6, 8, 10]
min_frames: 8    # 5 short but real sequences survive; only the all-zero a13_s09_e02 is dropped
options: {}
