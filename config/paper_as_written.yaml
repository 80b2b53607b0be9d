# The library method as the paper prints it (scale penalty toward 0, uniform prior p(X'_n) in Eq. 10),
# with the values of its free constants that scored best in the same random search that chose the
# package defaults (see README, "How the defaults were chosen"). For comparisons only:
#   promp-predictor experiments --out out/paper --params config/paper_as_written.yaml
#   promp-predictor benchmark lasa --params config/paper_as_written.yaml
forgetting_factor: 0.8
fit_forgetting_factor: 0.98
approach_decay: 1.3
continuity_weight: 0.12
scale_penalty: 0.023
scale_penalty_target: 0.0
noise_base: 0.086
noise_growth: 7.45
target_noise: 0.026
scale_prior_std: 1000.0
shift_prior_std: 1000.0
