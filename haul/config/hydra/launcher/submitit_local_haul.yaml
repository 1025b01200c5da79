# The Slurm launcher's local twin (same submitit machinery, jobs as local processes): for testing
# a cluster sweep on one machine.   python -m haul -m hydra/launcher=submitit_local_haul ...
defaults:
  - submitit_local
timeout_min: 60
cpus_per_task: 1
mem_gb: 4
nodes: 1
tasks_per_node: 1
