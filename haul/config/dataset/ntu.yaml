# NTU RGB+D 60/120 (Shahroudy et al., CVPR 2016; Liu et al., TPAMI 2019): SsssCcccPpppRrrrAaaa.skeleton, Kinect v2 25 joints.
# Labels are NTU's class ids A001..A120; the main actor of each sample is kept (one body, also in the
# two-person actions A050-A060, A106-A120).  Split: NTU RGB+D 60's cross-subject protocol, training
# performers 1, 2, 4, 5, 8, 9, 13-19, 25, 27, 28, 31, 34, 35, 38, test the other 20 of 1..40 (NTU 120's
# performers 41-106 are in neither list: +dataset=ntu120_xsub is its own cross-subject split).  The
# cross-view protocol is +dataset=ntu_cv, NTU 120's cross-setup +dataset=ntu120_xset.
defaults:
  - dataset_schema
  - _self_
name: ntu
source: ntu_rgbd
root: ${oc.env:HAUL_DATA_DIR,data}/ntu-rgbd
classes: null
train_subjects: [1, 2, 4, 5, 8, 9, 13, 14, 15, 16, 17, 18, 19, 25, 27, 28, 31, 34, 35, 38]
test_subjects: [3, 6, 7, 10, 11, 12, 20, 21, 22, 23, 24, 26, 29, 30, 32, 33, 36, 37, 39, 40]
protocol: split
# options (defaults in NtuRgbdSource): version: 60 here (NTU RGB+D 60's setups S001-S017 and actions
# A001-A060, the files this split is defined on; 120: every file), min_state: 1 (a used joint not tracked loses its frame; 2: inferred too),
# split_by: performer (the number that is the records' subject: performer, camera or setup)
options:
  version: 60
