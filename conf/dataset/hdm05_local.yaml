# Example of a user config: extends the packaged hdm05 option.  Files under conf/ are on the
# config search path whenever haul runs from this folder (or from $HAUL_CONFIG_DIR).
#   python -m haul +dataset=hdm05_local
defaults:
  - hdm05
  - _self_
name: hdm05_local
root: ../shared/data/hdm05
protocol: loso
