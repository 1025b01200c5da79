# One discrete DMP (Ijspeert et al. 2013, movement_primitives' convention) per feature and
# dimension, weights by batched ridge regression (haul-dmp plugin).
name: dmp
K: 10                 # Gaussian basis functions of the forcing term (>= 2)
alpha_z: 25.0         # transformation system: tau^2 y'' = alpha_z (beta_z (g - y) - tau y') + f(x)
beta_z: 6.25          # alpha_z / 4: critically damped
alpha_x: 4.605170185988091  # canonical system tau x' = -alpha_x x; ln(100): x(end) = 0.01
overlap: 0.8          # a basis function's value at the next centre
reg: 1.0              # ridge coefficient (movement_primitives: 0); chosen by LOSO on MSR Action3D training subjects (plateau for reg >= 1); use 0 for imitation
n_points: 100         # every demonstration is resampled to this many frames (tau = 1)
int_dt: 1.0e-3        # Euler sub-step of the rollouts (in units of tau)
var_floor: 1.0e-6     # added to the fitted residual variance of log_likelihood
batch_size: null      # samples fitted per chunk (null: all at once)
representation: [weights, goal, start]  # parts of the SVM input: weights, goal, start
