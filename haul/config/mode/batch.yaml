# The paper's batch mode: instances of one subject and class DTW-aligned and encoded together.
defaults:
  - mode_schema
  - _self_
name: batch
groups_per_subject: 2
