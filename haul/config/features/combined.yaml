# Limb differences xi (paper Eq. 1) plus joint vectors, one GMM per vector as for xi alone
# (haul.features.combined.CombinedFeatures): 10 xi + 9 root-relative joint positions (head,
# elbows, wrists, knees, ankles; body frame) + 1 hand-to-hand vector + 4 arm velocities
# (elbows/wrists relative to the neck) + 10 bone directions = 34 features.
# Chosen on MSR Action3D by experiments/msr_action3d_cv.py (LOSO over the training subjects).
# pairs: null uses the default limb-difference pairs; a block set to null uses its default list.
defaults:
  - combined_schema
  - _self_
name: combined
pairs: null
singularity_fix: true
positions: null   # root-relative joints in the body frame; [] turns the block off
hands: null
velocities: null
directions: null
velocity_scale: 1.0
