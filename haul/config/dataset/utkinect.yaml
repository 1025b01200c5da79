# UTKinect-Action3D (Xia et al., CVPR-W 2012): joints_sXX_eYY.txt + actionLabel.txt, Kinect 20 joints.
# Common protocol: leave-one-subject-out over 10 subjects.
defaults:
  - dataset_schema
  - _self_
name: utkinect
source: utkinect
root: ${oc.env:HAUL_DATA_DIR,data}/utkinect
classes: null
train_subjects: [1, 2, 3, 4, 5]
test_subjects: [6, 7, 8, 9, 10]
protocol: split
# segments hold as few as 3-5 tracked skeleton frames; they are resampled to 30 Hz by frame id
min_frames: 3
# options (defaults in UTKinectSource): resample_fps: 30.0 (one frame per video frame id; null keeps the
# tracked frames and gives each record its 'times'), id_fps: 30.0, labels: actionLabel.txt
options: {}
