# Issue 13, session 5: the Eq. 8 prior narrow with a heavy tail (Student-t, nu = 1; docs/method.md), the rest
# the package defaults. The fit holds (u_n, v_n) at (1, 0) within the library's spread and lets the data take
# over far outside it. Not the package defaults: with it the online learning's no-harm check fails at 75 %
# observed (test_learning.py: LASA held-out demos 0.54 -> 1.35 mm once a learned WShape joins the library),
# and on the arm bag the in-library error at 25 % observed is worse (0.256 against 0.153 rad; docs/method.md).
#   .venv/bin/python scripts/tune_defaults.py check --params config/heavy_tailed_prior.yaml
forgetting_factor: 0.95
fit_forgetting_factor: 0.99
approach_decay: 80.0
continuity_weight: 0.5
scale_penalty: 0.01
scale_penalty_target: 1.0
fit_prior_weight: 0.1
fit_scale_prior_std: 0.05
fit_shift_prior_std: 0.05
fit_prior_dof: 1.0
noise_base: 0.08
noise_growth: 1.4
scale_prior_std: 0.15
shift_prior_std: 0.05
target_noise: 0.01
fit_prior_linear_beyond: 1000000.0
fit_scale_prior_range_floor: 0.0
