# Euclidean DTW to a reference, resampled to a fixed length; time normalised to [0, 1].
defaults:
  - aligner_schema
  - _self_
name: dtw
length: 200
window: null
reference: medoid
