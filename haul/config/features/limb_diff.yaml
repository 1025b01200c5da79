# Limb-difference features xi (paper Eq. 1) with the singularity fix of Fig. 4.
# Each pair [p1, p2, p3] names two adjacent limbs p1->p2 and p2->p3 of the shared skeleton;
# xi = (p2 - p1) - (p3 - p2).  The default covers spine/neck/head, both arms and both legs.
defaults:
  - features_schema
  - _self_
name: limb_diff
pairs:
  - [root, spine, neck]
  - [spine, neck, head]
  - [neck, shoulder_l, elbow_l]
  - [shoulder_l, elbow_l, wrist_l]
  - [neck, shoulder_r, elbow_r]
  - [shoulder_r, elbow_r, wrist_r]
  - [root, hip_l, knee_l]
  - [hip_l, knee_l, ankle_l]
  - [root, hip_r, knee_r]
  - [hip_r, knee_r, ankle_r]
singularity_fix: true
