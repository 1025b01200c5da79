# One representation per instance.
defaults:
  - mode_schema
  - _self_
name: individual
