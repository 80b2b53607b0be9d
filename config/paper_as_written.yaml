# The library method as the paper prints it (scale penalty toward 0, no prior on the Eq. 8 fit, uniform
# prior p(X'_n) in Eq. 10),
# with the best values of its free constants found by the same search that chose the package
# defaults, rounded:
#   .venv/bin/python scripts/tune_defaults.py search --draws 200 --seed 11 --as-printed
# For comparisons only (docs/tuning.md, "How the defaults were chosen"):
#   promp-predictor experiments --out out/paper --params config/paper_as_written.yaml
#   promp-predictor benchmark lasa --params config/paper_as_written.yaml
forgetting_factor: 0.9
fit_forgetting_factor: 0.98
approach_decay: 34.0
continuity_weight: 0.17
scale_penalty: 0.0004
scale_penalty_target: 0.0
fit_prior_weight: 0.0
noise_base: 0.22
noise_growth: 3.0
target_noise: 0.018
scale_prior_std: 1000.0
shift_prior_std: 1000.0
fit_prior_linear_beyond: 1000000.0
fit_scale_prior_range_floor: 0.0
