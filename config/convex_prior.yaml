# Issue 13, session 6: the Eq. 8 prior narrow with a linear tail (pseudo-Huber, fit_prior_linear_beyond 0.8,
# the Gaussian fit_prior_dof), its scale prior narrowed on DoFs of a small range (fit_scale_prior_range_floor
# 0.2); docs/method.md "A convex tail". A 30-draw search around config/heavy_tailed_prior.yaml with the
# Student-t replaced by the pseudo-Huber cost, on the tuning groups (seed 6, spread 0.4); then by hand, for
# the arm bag's joint3 (range 0.02 rad against about 1 rad of the others), scale_prior_std 0.13 -> 0.5 and
# the range floor 0.2. Against the defaults: the online learning's no-harm check holds (LASA held-out demos
# at 75 %: 0.73 -> 0.75 mm with learning), LASA demos over 1.5x the baseline at 75 %: 3 of 45 (defaults 9),
# the arm bag in library 0.152 / 0.051 / 0.050 rad (0.153 / 0.053 / 0.055), the pen 0.013 / 0.007 / 0.006 m
# (0.018 / 0.007 / 0.006). Not yet the package defaults: worse than them on LASA's WShape (1.11 against
# 0.60 at 75 %) and on Tr6 at 50 % (1.64 against 1.41 x the baseline), and not measured with live timing.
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
