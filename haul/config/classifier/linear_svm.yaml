# One-against-rest linear SVM on unscaled vectors (for L2-normalised Fisher vectors): LinearSVC's
# problem, solved on the samples' Gram matrix when they are fewer than the dimensions
# (haul.classifiers.linear), else by liblinear.
defaults:
  - linear_svm_schema
  - _self_
name: linear_svm
C: 10.0
max_iter: 5000
