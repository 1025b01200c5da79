# RBF SVM, one-against-one (scikit-learn SVC), standardised inputs.
defaults:
  - svm_schema
  - _self_
name: svm
C: 1000.0
gamma: scale         # scale | auto | a number
gamma_factor: 0.003  # multiplies a scale/auto gamma (chosen by LOSO CV on MSR Action3D training subjects)
grid_search: false
