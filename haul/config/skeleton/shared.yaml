# The shared skeleton of the paper's Fig. 3(d) and its normalisation.
defaults:
  - skeleton_schema
  - _self_
name: shared
center: frame        # frame | first | none
scale: height        # height | none
body_frame: heading  # none | heading | first | frame
reference_frames: 10
