# The linear SVM on the Fisher vectors fused with a naive-Bayes nearest-neighbour classifier of
# frames (haul.classifiers.nbnn; needs encoder=fisher).  Chosen by leave-one-subject-out over MSR
# Action3D's training subjects 1,3,5,7,9 only, with this LinearSVC
# (experiments/msr_action3d_nbnn_fusion.py --lsvc): 128 k-means centres per class at beta 0.3,
# 94.2 % against 90.7 % for linear_svm alone (256 centres: 94.2 % at beta 0.5; 64: 92.8 % at most),
# the cheaper of the two best.
defaults:
  - fv_nbnn_schema
  - _self_
name: fv_nbnn
C: 10.0
max_iter: 5000
beta: 0.3
context: [-6, -3, 3, 6]
pca: 64
time_scale: 10.0
centers: 128
