# Plain CSV skeleton files (haul-csv plugin): <label>__<subject>__<take>.csv under dataset.root.
defaults:
  - dataset_schema
  - _self_
name: csv
source: csv
root: ${oc.env:HAUL_DATA_DIR,data}/csv
classes: null
train_subjects: null
test_subjects: null
options:
  fps: 30.0
