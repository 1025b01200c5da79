# No playback: the playback stage is skipped.
defaults:
  - playback_schema
  - _self_
name: null
