# Issue 13: the Eq. 8 prior narrow with a linear tail (pseudo-Huber, fit_prior_linear_beyond 0.8, the Gaussian
# fit_prior_dof), DoFs of a small range counted in units of 0.2 x the largest range (fit_scale_prior_range_floor:
# Eq. 8 narrows their scale prior, Eq. 10 counts their residuals, shift and scale in that unit); docs/method.md
# "A convex tail". A 30-draw search around config/heavy_tailed_prior.yaml with the pseudo-Huber cost on the tuning
# groups (seed 6, spread 0.4), then scale_prior_std 0.13 -> 0.5 and the range floor 0.2 by hand (docs/tuning.md).
# The package defaults since session 7 (config/session4_defaults.yaml: the ones before).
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
fit_scale_prior_range_floor: 0.2
noise_base: 0.052
noise_growth: 1.3658
scale_prior_std: 0.5
shift_prior_std: 0.052
target_noise: 0.007
