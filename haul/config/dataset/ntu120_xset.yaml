# NTU RGB+D 120, cross-setup protocol (Liu et al., TPAMI 2019): train on the samples of the even setup
# numbers, test on the odd ones (S001-S032).  The records' subject is the setup (split_by: setup; the
# performer is in meta).  Otherwise as +dataset=ntu.
defaults:
  - ntu
  - _self_
name: ntu120_xset
train_subjects: [2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30, 32]
test_subjects: [1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31]
options:
  version: 120
  split_by: setup
