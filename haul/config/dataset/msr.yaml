# MSR Daily Activity 3D (Wang et al., CVPR 2012): aXX_sYY_eZZ_skeleton.txt, Kinect 20 joints.
# Paper protocol: train subjects 1-6, test 7-10.
defaults:
  - dataset_schema
  - _self_
name: msr
source: msr
root: ${oc.env:HAUL_DATA_DIR,data}/msr-daily
classes: null
train_subjects: [1, 2, 3, 4, 5, 6]
test_subjects: [7, 8, 9, 10]
options: {}
