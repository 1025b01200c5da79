# features=combined_arms: the combined set for Kinect recognition with encoder=fisher
# (haul.features.combined.CombinedFeatures): 10 xi + 15 joint vectors in the body frame (the 9
# root-relative head, elbows, wrists, knees and ankles of features=combined, plus both wrists
# relative to the neck and to the head, and both shoulders relative to the root) + 1 hand-to-hand
# vector + 4 arm velocities, no bone directions = 30 features.
# Chosen on MSR Action3D by experiments/msr_action3d_fisher_explore.py (leave-one-subject-out over
# the training subjects 1,3,5,7,9 only, encoder=fisher acceleration=10): 89.3 % against 88.3 % for
# features=combined; dropping the bone directions alone changed nothing (88.3 %) and makes the
# fast path cheaper.
defaults:
  - combined_schema
  - _self_
name: combined_arms
pairs: null
singularity_fix: true
positions: [[root, head], [root, elbow_l], [root, wrist_l], [root, elbow_r], [root, wrist_r],
            [root, knee_l], [root, ankle_l], [root, knee_r], [root, ankle_r],
            [neck, wrist_l], [neck, wrist_r], [head, wrist_l], [head, wrist_r],
            [root, shoulder_l], [root, shoulder_r]]
hands: null
velocities: null
directions: []
velocity_scale: 1.0
