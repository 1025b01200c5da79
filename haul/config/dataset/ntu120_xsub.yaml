# NTU RGB+D 120, cross-subject protocol (Liu et al., TPAMI 2019): train on the 53 performers below,
# test on the other 53 of 1..106, every setup.  Otherwise as +dataset=ntu (subject = performer).
defaults:
  - ntu
  - _self_
name: ntu120_xsub
train_subjects: [1, 2, 4, 5, 8, 9, 13, 14, 15, 16, 17, 18, 19, 25, 27, 28, 31, 34, 35, 38, 45, 46, 47, 49,
                 50, 52, 53, 54, 55, 56, 57, 58, 59, 70, 74, 78, 80, 81, 82, 83, 84, 85, 86, 89, 91, 92, 93,
                 94, 95, 97, 98, 100, 103]
# null: every performer not trained on (the other 53 of 1..106)
test_subjects: null
options:
  version: 120
