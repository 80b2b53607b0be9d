# The package defaults of sessions 4-6 (scripts/tune_defaults.py search --draws 200 --seed 12, docs/tuning.md):
# a Gaussian Eq. 8 prior, scale_penalty 1, Eq. 10 in each DoF's own range. Replaced in session 7 by the
# parameters of config/convex_prior.yaml (docs/method.md "A convex tail").
#   .venv/bin/python scripts/tune_defaults.py check --params config/session4_defaults.yaml
forgetting_factor: 0.95
fit_forgetting_factor: 0.99
approach_decay: 80.0
continuity_weight: 0.5
scale_penalty: 1.0
scale_penalty_target: 1.0
fit_prior_weight: 0.5
fit_scale_prior_std: 0.7
fit_shift_prior_std: 0.56
fit_prior_dof: 1000000.0
fit_prior_linear_beyond: 1000000.0
fit_scale_prior_range_floor: 0.0
noise_base: 0.08
noise_growth: 1.4
scale_prior_std: 0.15
shift_prior_std: 0.05
target_noise: 0.01
