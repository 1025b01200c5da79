# Fisher vectors against one universal diagonal GMM per feature over (xi, velocity, acceleration),
# fitted once on the training frames (haul.encoders.fisher); temporal pyramid, power + intra + L2
# normalisation.  Test time is one E-step per sequence, no EM.  Values chosen by leave-one-subject-out
# over MSR Action3D's training subjects 1,3,5,7,9 only: experiments/msr_action3d_fisher_cv.py chose
# K, velocity, pyramid and intra (LOSO 87.3 %); experiments/msr_action3d_fisher_explore.py then chose
# acceleration: 10 (LOSO 88.3 % against 87.3 % without; scales 5 and 30 gave 87.3 and 86.6 %) and,
# with it, features=combined_arms (89.3 %), then velocity: 5 on those features (90.4 %; 3 and 7
# gave 90.0 %, 10 gave 89.3 %), then power: 1.0 (91.4 %, as 0.6, 0.7 and 0.8; 0.5 gave 90.4 %:
# the tie was broken towards the cheapest fast path, no power step).  Kernel SVMs on the linear
# kernel stand in for linear_svm in those LOSO runs.
defaults:
  - fisher_schema
  - _self_
name: fisher
K: 16
velocity: 5.0
acceleration: 10.0
time: false
pyramid: [1, 2, 3]
representation: [means, variances]
power: 1.0
intra: true
reg_covar: 1.0e-3
tol: 1.0e-3
max_iter: 100
init: kmeans++
init_iter: 10
# k-means initialisation on at most this many evenly spaced frames, EM on all of them: 4096 fits
# the universal GMMs about 1.5x faster on one thread (LOSO 90.7 %; 2048: 91.1 %), null: all frames
init_points: null
max_frames: null
