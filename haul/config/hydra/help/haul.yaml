# haul's --help page (hydra.help): what haul does, the tasks, the config groups, examples, results.
# ${haul_help:...} is filled by haul.help (the groups on Hydra's search path, schemas left out).
app_name: haul
header: |-
  haul (human activity unified learning): from 3D human skeleton recordings (Kinect 20-joint,
  MoCap 31-joint) learn what a person does (action labels: one GMM per limb feature, then an SVM)
  and how to do it (motion trajectories: incremental GMMs and GMR), then retarget the motion to a
  NAO robot (IK, DART playback, files a real NAO runs).

  Usage: python -m haul [--help [GROUP]] [-m] [group=option ...] [key=value ...]
footer: |-
  Results: each run writes outputs/<date>/<time>_<dataset>/ under the current folder (metrics.json,
  report.html, confusion.png, model.pt, trajectories/, robot/, haul.log; task=stream:
  frame_labels.csv, live_labels.csv, timeline.png, report.html); a sweep (-m) writes
  multirun/<date>/<time>/<job>/ plus report.html and accuracy_table.md at its root.
  More: python -m haul --help GROUP (options with descriptions), --cfg job (the full config),
  --hydra-help (Hydra's flags), README.md.
template: |-
  ${hydra.help.header}

  == Tasks ==
  ${haul_help:tasks}

  == Config groups (group=OPTION; dataset is added with +dataset=NAME) ==
  ${haul_help:groups}

  == Examples ==
    python -m haul                                        # the main job on the synthetic dataset
    python -m haul +dataset=msr encoder.K=10 mode=batch   # MSR Daily Activity 3D, batch mode, K=10
    python -m haul +dataset=hdm05 dataset.root=../shared/data/hdm05 dataset.protocol=loso
    python -m haul -m encoder.K=5,10,15,20 mode=individual,batch   # a sweep, one report page
    python -m haul task=classify model=outputs/DAY/TIME_synthetic/model.pt input=FILE_OR_DIR
    kinect_bridge | python -m haul task=stream model=outputs/DAY/TIME_synthetic/model.pt input=-

  ${hydra.help.footer}
