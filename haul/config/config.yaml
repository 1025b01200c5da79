# haul primary config.  Groups mirror the component registries one to one.
# With no +dataset=NAME the embedded synthetic dataset is used (the schema's default).
defaults:
  - haul_schema
  - skeleton: shared
  - features: combined
  - aligner: dtw
  - encoder: fisher
  - classifier: linear_svm
  - robot: nao
  - playback: dart
  - mode: individual
  - task: run
  - override hydra/launcher: local_joblib
  - override hydra/help: haul
  - _self_

seed: 0
device: cpu
threads: 1
progress: true

hydra:
  job:
    name: haul
    chdir: false
  callbacks:
    # at the end of a sweep: report.html, accuracy.png and accuracy_table.{md,csv} at its root,
    # and the summary table on the console (haul.report.sweep_page)
    sweep_report:
      _target_: haul.report.sweep_page.SweepReport
    run_folder:  # single runs: Hydra writes .hydra/ and haul.log into a staging folder (haul/io.py)
      _target_: haul.app.RunFolderCallback
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}_${dataset.name}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    # haul_stage locks the job folder and returns its staging folder (all-or-nothing, see haul/io.py)
    subdir: ${haul_stage:${hydra.sweep.dir},${hydra.job.num}_${hydra.job.override_dirname}}
  job_logging:
    version: 1
    formatters:
      simple:
        format: "[%(asctime)s][%(name)s][%(levelname)s] - %(message)s"
      short:
        format: "%(levelname)s %(name)s: %(message)s"
    handlers:
      console:
        class: logging.StreamHandler
        formatter: short
        level: WARNING
        stream: ext://sys.stderr
      file:
        class: logging.FileHandler
        formatter: simple
        filename: ${hydra.runtime.output_dir}/${hydra.job.name}.log
    root:
      level: INFO
      handlers: [console, file]
    disable_existing_loggers: false
