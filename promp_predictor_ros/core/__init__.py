"""Pure numpy/scipy core of promp_predictor_ros (no ROS import).

>>> from promp_predictor_ros.core import ProMPLibrary, make_predictor
"""

from .basis import RBFBasis
from .calibration import CalibratedPrediction, CalibratedPredictor
from .library import LibraryFormatError, ProMPLibrary
from .metrics import band_scores, gaussian_crps, gaussian_nll, mahalanobis_error, mean_distance, novelty
from .parameters import METHODS, PARAMETERS, TOOL_DEFAULTS, Method, ParameterSpec, validate_parameters
from .predictors import (
    BaselinePredictor,
    LibraryPredictor,
    Prediction,
    blend,
    condition,
    make_predictor,
    parameter_defaults,
)
from .promp import ProMP, fit_weights, train_promp

__all__ = [
    "RBFBasis", "ProMP", "ProMPLibrary", "LibraryFormatError", "train_promp", "fit_weights",
    "LibraryPredictor", "BaselinePredictor", "Prediction", "make_predictor", "blend", "condition",
    "METHODS", "Method", "PARAMETERS", "ParameterSpec", "validate_parameters", "parameter_defaults", "TOOL_DEFAULTS",
    "mean_distance", "mahalanobis_error", "novelty", "band_scores", "gaussian_crps", "gaussian_nll",
    "CalibratedPredictor", "CalibratedPrediction",
]
