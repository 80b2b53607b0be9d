# Defaults of the promp_predictor node, written by `predictor_node --write-params FILE`.
#   ros2 run promp_predictor_ros predictor_node --ros-args --params-file config/predictor.yaml
# Keyed /** so that it applies to the node under any name and namespace (-r __node:=..., launch files).
/**:
  ros__parameters:
    # read-only: library file (.npz or .yaml); a relative path is looked up in the working directory, then in the package's share directory
    library_path: "config/arm_library.npz"
    # read-only: message type of 'observations': joint_state or point
    input_type: "joint_state"
    # read-only: joint_state input: joints to predict, in this order; unset or empty takes the library's DoF names (a message without one of them is dropped), or, for a library whose DoFs have no names, every joint of the message in message order
    # joint_names: []
    # read-only: point input: the coordinates to predict, e.g. 'xy'
    point_axes: "xy"
    # read-only: take the samples in a thread of their own, which costs less per sample than the executor; false: the executor takes them. Without the rclpy internals the thread needs, the executor takes them anyway
    input_thread: true
    # frame of ~/path and ~/markers when the input header has no frame_id
    frame_id: "world"
    # 'library': the paper's library method (Oikonomou et al. 2024); 'baseline': classify and condition (Dermy et al. 2017)
    method: "library"
    # 'service': a movement starts at the first sample after start-up or after ~/reset; once it ends, samples are ignored until the next ~/reset; 'first_sample': as 'service', but after a movement ends the next sample starts a new one; 'motion': a movement starts when the speed exceeds start_speed after a rest and ends after rest_time below start_speed; its first sample is where the speed began to rise (start_backdate) or the last sample below start_speed
    start_mode: "service"
    # speed (Euclidean norm over the DoFs, input units per second) above which a movement starts, and below which the body rests, in start_mode 'motion'; range (0, 1e+06]
    start_speed: 0.05
    # seconds below start_speed that end a movement in start_mode 'motion'; range (0, 3600]
    rest_time: 0.5
    # in start_mode 'motion', start a movement where the speed began to rise (the latest sample from which it rose step after step to above start_speed, at most 1000 samples back) instead of at the last sample below start_speed; range {false, true} (or 0, 1)
    start_backdate: true
    # a movement ends when its time passes (1 + overrun) x its duration (the fixed one or the estimate); range [0, 10]
    overrun: 0.2
    # most predictions published per second of stamp time; 0 publishes after every sample; range [0, 100000]
    publish_rate: 0.0
    # most trajectory, path and marker messages per second of stamp time (they cost far more to build than the arrays); 0 sends them with every published prediction; range [0, 100000]
    display_rate: 10.0
    # half-width of the lower/upper band in standard deviations; range [0, 100]
    band_sigma: 2.0
    # a sample stamped more than this many seconds after the previous one is dropped (stamp_jump); range (0, 1e+09]
    max_stamp_jump: 10.0
    # movement duration in seconds that maps time to phase; 0 estimates it online; range [0, 86400]
    duration: 0.0
    # slowest speed considered, relative to each primitive's mean demonstration duration (the longest duration hypothesis is its duration / speed_min); range [0.05, 1]
    speed_min: 0.5
    # fastest speed considered, relative to each primitive's mean demonstration duration; range [1, 20]
    speed_max: 2.0
    # candidate speeds per primitive, log-spaced over [speed_min, speed_max]; range [3, 201]
    speed_candidates: 15
    # standard deviation of the prior on the log speed added (in quadrature) to each primitive's relative duration spread in the library; range [0.001, 10]
    speed_prior_std: 0.15
    # prior standard deviation of a sample about a primitive's affine fit, as a fraction of each DoF's range (library method's duration estimate); range [0.0001, 10]
    timing_noise: 0.02
    # independent samples a movement of the library's mean duration counts as in the library method's duration estimate (samples along a smooth curve are not independent); range [0.1, 100000]
    timing_evidence: 20.0
    # time constant over which the library method's duration estimate forgets old samples, as a multiple of the library's mean duration (0: it never forgets); range [0, 1000]
    timing_memory: 0.3
    # least time between samples the library method's duration estimate scores, as a fraction of the library's mean duration (0: every sample); range [0, 0.1]
    timing_interval: 0.005
    # RLS forgetting factor lambda of the target weights (Eq. 5), per 1 % of phase; range [0.5, 1]
    forgetting_factor: 0.9264
    # RLS forgetting factor of the scale/shift fit (Eqs. 4, 8), per 1 % of phase; range [0.5, 1]
    fit_forgetting_factor: 0.9896
    # decay rate r of the approach coefficients away from the current phase (Eq. 7); range [0, 1000]
    approach_decay: 100.6666
    # weight h1 of the continuity row of the fit (Eq. 8); range [0, 1e+06]
    continuity_weight: 0.8923
    # weight h2 of the soft constraint on the scale u_n (Eq. 8); range (0, 1e+06]
    scale_penalty: 0.0061
    # value the soft constraint h2 pulls the scale u_n toward (Eq. 8 as printed: 0); range [0, 10]
    scale_penalty_target: 1.0
    # weight of the prior of the scale/shift fit (Eq. 8), pseudo-observations that are not forgotten, in units of 1 % of phase of data (0: no prior, as printed); range [0, 1e+06]
    fit_prior_weight: 0.1347
    # standard deviation of log u_n in the prior of the fit (Eq. 8; log-normal: 0.5x and 2x equally plausible); range [0.001, 1000]
    fit_scale_prior_std: 0.0235
    # standard deviation of v_n in the prior of the fit (Eq. 8), as a fraction of each DoF's range; range [0.001, 1000]
    fit_shift_prior_std: 0.0594
    # degrees of freedom nu of the Student-t prior of the fit on log u_n and v_n (Eq. 8): small, a movement far outside the prior's width overrules it; the upper end is the Gaussian prior; range [0.1, 1e+06]
    fit_prior_dof: 1000000.0
    # a DoF whose range is below this fraction of the largest DoF's range counts in units of fraction x largest range (its effective range): the standard deviation of log u_n in the prior of the fit (Eq. 8) is narrowed by range / effective range, so that a joint that hardly moves next to the others keeps its scale near 1, and Eq. 10 counts its residuals, shift and scale (by the value it moves) in its effective range, so that it cannot decide alone which primitive explains the movement (0: off, as printed); range [0, 1]
    fit_scale_prior_range_floor: 0.2
    # standard deviations c beyond which the cost of the prior of the fit (Eq. 8) grows linearly, not quadratically (pseudo-Huber, convex: with the Gaussian fit_prior_dof one minimum); small, the evidence overrules a narrow prior smoothly; the upper end is the quadratic cost; range [0.01, 1e+06]
    fit_prior_linear_beyond: 0.8047
    # standard deviation of the most recent via-point, as a fraction of each DoF's range (sqrt of r1 in Eq. 15); range [0.0001, 10]
    noise_base: 0.052
    # growth rate r2 of the via-point variance with age in phase (Eq. 15); range [0, 1000]
    noise_growth: 1.3658
    # standard deviation of the prior p(X'_n) on the scale u_n around 1 (Eq. 10; the paper's uniform prior is the upper end); range [0.001, 1000]
    scale_prior_std: 0.5
    # standard deviation of the prior p(X'_n) on the shift v_n around 0, as a fraction of each DoF's range (Eq. 10; the paper's uniform prior is the upper end); range [0.001, 1000]
    shift_prior_std: 0.052
    # standard deviation of the target-weight estimate, as a fraction of each DoF's range (sigma_w-hat of Eq. 11); range [0.0001, 10]
    target_noise: 0.007
    # standard deviation of the sensor noise, as a fraction of each DoF's range in the library (Sigma_y of Eq. 2, Sigma_o of Eq. 16); range [0.0001, 10]
    observation_noise: 0.01
    # number of phases in [0, 1] at which the prediction is returned; range [2, 100000]
    horizon: 100
    # plausibility bound: a sample more than this many of a DoF's ranges outside the library's values of that DoF is refused and changes nothing; range [0, 1e+09]
    max_deviation: 1000.0
    # scale the predicted variance, per DoF and growing with how far ahead, by what the movement's own samples said of the earlier predictions; the mean is never changed; range {false, true} (or 0, 1)
    calibration: true
    # forgetting factor of the calibration's statistics of standardized errors, per 1 % of phase; range [0.5, 1]
    calibration_forgetting: 0.99
    # weight of the calibration's prior (the raw variance), in standardized errors of one sample per 1 % of phase; range [0, 10000]
    calibration_prior_weight: 30.0
    # at the end of a movement, 'off': nothing; 'suggest': decide added / merged / ignored and publish it on ~/learning; 'auto': also grow the library (from the next movement on); one of off, suggest, auto
    learning: "suggest"
    # merged into the nearest primitive when its novelty (mean distance over the time-normalized movement, fraction of the library's range, over sqrt(1 + 1/n_demos)) is at most this; range [0, 10]
    learning_merge_distance: 0.05
    # added as a new primitive when the nearest primitive's novelty is at least this (between the two: ignored as ambiguous); not below learning_merge_distance; range [0, 10]
    learning_add_distance: 0.06
    # also merged into the nearest primitive when its novelty is at most this times the second nearest's (and below 1.5 times learning_add_distance): a distinct match; 0: never; range [0, 1]
    learning_distinct_ratio: 0.5
    # ignored when shorter than this times the library's mean duration; range [0, 100]
    learning_min_duration: 0.3
    # ignored when the RMS residual of the movement's own weight fit (Eq. 1) is above this fraction of the library's range; range [0, 10]
    learning_max_residual: 0.05
    # ignored when more than this fraction of the movement's samples was dropped; range [0, 1]
    learning_max_dropped: 0.05
    # largest library learning grows (further novel movements are ignored); range [1, 1000]
    max_primitives: 20
    # where ~/save_library writes the grown library; empty: beside library_path with '.learned' before its suffix (the library_path file itself only when named here)
    save_path: ""
