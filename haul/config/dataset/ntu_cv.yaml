# NTU RGB+D 60, cross-view protocol (Shahroudy et al., CVPR 2016): train on cameras 2 and 3, test on
# camera 1, every performer.  The records' subject is the camera (split_by: camera; the performer is
# in meta), so dataset.train_subjects / test_subjects list cameras, and protocol=loso leaves one
# camera out.  Otherwise as +dataset=ntu.
defaults:
  - ntu
  - _self_
name: ntu_cv
train_subjects: [2, 3]
test_subjects: [1]
options:
  version: 60
  split_by: camera
