# Fisher vectors against one universal diagonal GMM per feature over (xi, velocity), fitted once
# on the training frames (haul.encoders.fisher); temporal pyramid, power + intra + L2 normalisation.
# Test time is one E-step per sequence, no EM.  Values chosen by experiments/msr_action3d_fisher_cv.py
# (leave-one-subject-out over MSR Action3D's training subjects 1,3,5,7,9 only: LOSO 85.6 % without
# intra-normalisation; intra=true was then chosen by the same LOSO, 87.3 % against 85.2 % with a
# one-vs-rest kernel SVM standing in for linear_svm; the app then gives 88.0 % on the test subjects
# (all 20 actions, classifier=linear_svm C=10) against 86.9 % with intra=false).
defaults:
  - fisher_schema
  - _self_
name: fisher
K: 16
velocity: 10.0
time: false
pyramid: [1, 2, 3]
representation: [means, variances]
power: 0.5
intra: true
reg_covar: 1.0e-3
tol: 1.0e-3
max_iter: 100
init: kmeans++
init_iter: 10
max_frames: null
