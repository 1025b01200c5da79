# One GMM per feature over (time, xi), fitted by batched EM.
defaults:
  - gmm_schema
  - _self_
name: gmm
K: 10
covariance_type: full   # full | diag
init: kmeans++          # kmeans++ | time_bins
n_init: 1
reg_covar: 1.0e-2        # chosen by LOSO cross-validation on MSR Action3D's training subjects
tol: 1.0e-3
max_iter: 100
batch_size: null        # models per EM call (null: automatic chunks)
representation: [means, priors, covariances]  # SVM input: means (Eq. 6) and optionally priors, covariances
