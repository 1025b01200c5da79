# Sweeps through Ray (pip install -e ".[ray]": hydra-ray-launcher): a local Ray instance with 2 CPUs,
# one CPU (and one torch thread) per haul job.  For an existing cluster set
# hydra.launcher.ray.init.address=HOST:PORT (and raise num_cpus).
#   python -m haul -m hydra/launcher=ray_local encoder.K=5,10 ...
defaults:
  - ray
ray:
  init:
    address: null
    num_cpus: 2
    include_dashboard: false
  remote:
    num_cpus: 1
