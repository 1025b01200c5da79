# Sweeps on a Slurm cluster through hydra-submitit-launcher (pip install hydra-submitit-launcher):
#   python -m haul -m hydra/launcher=slurm hydra.launcher.partition=NAME +dataset=hdm05 ...
# One haul job per array task; each uses one CPU and one torch thread unless overridden.
defaults:
  - submitit_slurm
timeout_min: 120
cpus_per_task: 1
mem_gb: 8
nodes: 1
tasks_per_node: 1
array_parallelism: 64
