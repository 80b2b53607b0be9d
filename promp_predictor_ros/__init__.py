"""promp_predictor_ros: online prediction of movements with a library of ProMPs."""
