# Issue 13, session 6: the Eq. 8 prior narrow with a linear tail (pseudo-Huber, fit_prior_linear_beyond 0.8,
# the Gaussian fit_prior_dof; docs/method.md "A convex tail"). A 30-draw search around
# config/heavy_tailed_prior.yaml with the Student-t replaced by the pseudo-Huber cost, on the tuning groups
# (seed 6, spread 0.4), then scale_prior_std 0.13 -> 0.5 by hand for the arm bag's lift. The convex cost
# passes the online learning's no-harm check that the Student-t fails (LASA held-out demos at 75 %: 0.73 ->
# 0.75 mm with learning). Not the package defaults: on the arm bag the in-library error at 25 % observed
# is 0.228 against the defaults' 0.153 rad (reach 3.8 s: 0.73 against 0.04 rad; docs/method.md).
#   .venv/bin/python scripts/tune_defaults.py check --params config/convex_prior.yaml
forgetting_factor: 0.9264
fit_forgetting_factor: 0.9896
approach_decay: 100.6666
continuity_weight: 0.8923
scale_penalty: 0.0061
scale_penalty_target: 1.0
fit_prior_weight: 0.1347
fit_scale_prior_std: 0.0235
fit_shift_prior_std: 0.0594
fit_prior_dof: 1000000.0
fit_prior_linear_beyond: 0.8047
noise_base: 0.052
noise_growth: 1.3658
scale_prior_std: 0.5
shift_prior_std: 0.052
target_noise: 0.007
