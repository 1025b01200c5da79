# haul's default sweep launcher: joblib, 2 parallel jobs (each job runs one torch thread, `threads: 1`).
#   python -m haul -m encoder.K=5,10,15,20 mode=individual,batch
defaults:
  - joblib
n_jobs: 2
