# RBF SVM, one-against-one (scikit-learn SVC), standardised inputs.
defaults:
  - svm_schema
  - _self_
name: svm
C: 10.0
gamma: scale
grid_search: false
