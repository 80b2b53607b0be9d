# The library method re-tuned for issue 13 (scripts/tune_defaults.py, docs/tuning.md): an Eq. 8 fit that
# follows the movement (the prior weak, the per-sample scale penalty nearly off). Not the package
# defaults: with it the calibration layer's coverage on draws of the library's own primitive is 0.87
# at 25 and 50 % observed (test_calibration.py asks 0.95 +- 0.03), and LASA's novel shapes are worse
# than the baseline at 75 % observed (docs/tuning.md).
# With the Gaussian prior of the fit (fit_prior_dof 1e6, the package default), as measured.
#   promp-predictor benchmark synthetic --params config/adaptive.yaml
#   .venv/bin/python scripts/tune_defaults.py check --params config/adaptive.yaml
forgetting_factor: 0.82
fit_forgetting_factor: 0.965
approach_decay: 95.0
continuity_weight: 1.0
scale_penalty: 0.001
scale_penalty_target: 1.0
fit_prior_weight: 0.009
fit_scale_prior_std: 0.7
fit_shift_prior_std: 0.56
noise_base: 0.053
noise_growth: 2.6
scale_prior_std: 0.21
shift_prior_std: 0.066
target_noise: 0.0045
fit_prior_dof: 1000000.0
fit_prior_linear_beyond: 1000000.0
fit_scale_prior_range_floor: 0.0
