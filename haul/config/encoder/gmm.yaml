# One GMM per feature over (time, xi), fitted by batched EM.
defaults:
  - gmm_schema
  - _self_
name: gmm
K: 10
init: kmeans++
reg_covar: 1.0e-4
tol: 1.0e-3
max_iter: 100
representation: [means]
