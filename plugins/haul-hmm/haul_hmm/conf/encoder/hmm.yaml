# One Gaussian HMM per feature over the feature vectors xi, fitted by batched Baum-Welch
# (haul-hmm plugin).  Plain YAML: the keys are checked by HMMEncoder itself.
# K, reg_covar and the representation were chosen by leave-one-subject-out cross-validation
# on MSR Action3D's training subjects (1, 3, 5, 7, 9), as the gmm option's reg_covar.
# The main job's trajectory stage has its own keys (trajectory.K, reg_covar, tol); it does not read these.
name: hmm
K: 5                       # hidden states per HMM
topology: left_to_right    # left_to_right | ergodic
covariance_type: full      # full | diag
n_iter: 50                 # Baum-Welch iterations at most
tol: 1.0e-3                # convergence: change of the mean log-likelihood per frame
reg_covar: 3.0e-2          # added to every covariance's diagonal (data units)
max_jump: 1                # left_to_right: largest forward jump (1: no state skipped)
init_method: auto          # auto (segments for left_to_right, kmeans for ergodic) | segments | kmeans
use_time: false            # observe (t, xi) instead of xi
batch_size: null           # models per Baum-Welch call (null: automatic chunks)
representation: [means, transitions, covariances]  # of means, transitions, durations, occupancy, times, start, transmat, covariances
