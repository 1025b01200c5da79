# Limb-difference features xi (paper Eq. 1) with the singularity fix of Fig. 4.
# pairs: null uses the default list (spine/neck/head, both arms, both legs); or give [[p1, p2, p3], ...].
defaults:
  - features_schema
  - _self_
name: limb_diff
pairs: null
singularity_fix: true
