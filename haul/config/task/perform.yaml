# Play exported motions on a NAO through qi: task=perform input=RUN_DIR perform.address=tcp://IP:9559
# (perform.dry_run=true only checks; python -m haul.naoqi.sim_server serves a simulated NAO).
defaults:
  - task_schema
  - _self_
name: perform
