"""Named, range-checked parameters of the two predictors."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum

#: Forgetting factors are given per this much phase (1 % of the movement) so
#: that a predictor behaves the same at 100 Hz and at 1 kHz: over a phase step
#: dz the forgetting applied is ``factor ** (dz / PHASE_UNIT)``.
PHASE_UNIT = 0.01
#: ``fit_prior_linear_beyond`` at this value (its upper end) is the quadratic cost of the Eq. 8 prior.
FIT_PRIOR_QUADRATIC = 1e6


class Method(StrEnum):
    """The predictors: the paper's library method and the Dermy et al. baseline."""

    LIBRARY = "library"
    BASELINE = "baseline"


#: Every method's name, in the order the tools report them.
METHODS = tuple(Method)


@dataclass(frozen=True)
class ParameterSpec:
    """One predictor parameter: its default, closed range and meaning.

    A ``boolean`` parameter is an on/off switch: its range is [0, 1] and it
    takes True/False or the numbers 0 and 1 (a ROS double parameter set to 0.0
    or 1.0 passes), and :meth:`validate` returns a bool.
    """

    name: str
    default: float
    low: float
    high: float
    description: str
    integer: bool = False
    low_open: bool = False
    boolean: bool = False

    def validate(self, value):
        """Return ``value`` converted, or raise ValueError naming the parameter and its range."""
        if self.boolean:
            if isinstance(value, bool) or (isinstance(value, (int, float)) and value in (0, 1)):
                return bool(value)
            raise ValueError(f"parameter '{self.name}' must be in {self.range_text()}, got {value!r}")
        kind = "an integer" if self.integer else "a number"
        if isinstance(value, bool):
            raise ValueError(f"parameter '{self.name}' must be {kind} in {self.range_text()}, got {value!r}")
        try:
            converted = int(value) if self.integer else float(value)
        except (TypeError, ValueError):
            raise ValueError(f"parameter '{self.name}' must be {kind} in {self.range_text()}, "
                             f"got {value!r}") from None
        if self.integer and converted != value:
            raise ValueError(f"parameter '{self.name}' must be {kind} in {self.range_text()}, got {value!r}")
        too_low = converted <= self.low if self.low_open else converted < self.low
        if not (converted == converted) or too_low or converted > self.high:
            raise ValueError(f"parameter '{self.name}' must be in {self.range_text()}, got {value!r}")
        return converted

    def range_text(self) -> str:
        if self.boolean:
            return "{false, true} (or 0, 1)"
        return f"{'(' if self.low_open else '['}{self.low:g}, {self.high:g}]"


_COMMON = (
    ParameterSpec("observation_noise", 0.01, 1e-4, 10.0,
                  "standard deviation of the sensor noise, as a fraction of each DoF's range in the "
                  "library (Sigma_y of Eq. 2, Sigma_o of Eq. 16)"),
    ParameterSpec("horizon", 100, 2, 100000,
                  "number of phases in [0, 1] at which the prediction is returned", integer=True),
    ParameterSpec("max_deviation", 1000.0, 0.0, 1e9,
                  "plausibility bound: a sample more than this many of a DoF's ranges outside the library's "
                  "values of that DoF is refused and changes nothing"),
)

_LIBRARY = (
    ParameterSpec("forgetting_factor", 0.9264, 0.5, 1.0,
                  "RLS forgetting factor lambda of the target weights (Eq. 5), per 1 % of phase"),
    ParameterSpec("fit_forgetting_factor", 0.9896, 0.5, 1.0,
                  "RLS forgetting factor of the scale/shift fit (Eqs. 4, 8), per 1 % of phase"),
    ParameterSpec("approach_decay", 100.6666, 0.0, 1000.0,
                  "decay rate r of the approach coefficients away from the current phase (Eq. 7)"),
    ParameterSpec("continuity_weight", 0.8923, 0.0, 1e6,
                  "weight h1 of the continuity row of the fit (Eq. 8)"),
    ParameterSpec("scale_penalty", 0.0061, 0.0, 1e6,
                  "weight h2 of the soft constraint on the scale u_n (Eq. 8)", low_open=True),
    ParameterSpec("scale_penalty_target", 1.0, 0.0, 10.0,
                  "value the soft constraint h2 pulls the scale u_n toward (Eq. 8 as printed: 0)"),
    ParameterSpec("fit_prior_weight", 0.1347, 0.0, 1e6,
                  "weight of the prior of the scale/shift fit (Eq. 8), pseudo-observations that are not forgotten, "
                  "in units of 1 % of phase of data (0: no prior, as printed)"),
    ParameterSpec("fit_scale_prior_std", 0.0235, 1e-3, 1e3,
                  "standard deviation of log u_n in the prior of the fit (Eq. 8; log-normal: 0.5x and 2x "
                  "equally plausible)"),
    ParameterSpec("fit_shift_prior_std", 0.0594, 1e-3, 1e3,
                  "standard deviation of v_n in the prior of the fit (Eq. 8), as a fraction of each DoF's range"),
    ParameterSpec("fit_prior_dof", 1e6, 0.1, 1e6,
                  "degrees of freedom nu of the Student-t prior of the fit on log u_n and v_n (Eq. 8): small, a "
                  "movement far outside the prior's width overrules it; the upper end is the Gaussian prior"),
    ParameterSpec("fit_scale_prior_range_floor", 0.2, 0.0, 1.0,
                  "a DoF whose range is below this fraction of the largest DoF's range counts in units of "
                  "fraction x largest range (its effective range): the standard deviation of log u_n in the prior "
                  "of the fit (Eq. 8) is narrowed by range / effective range, so that a joint that hardly moves "
                  "next to the others keeps its scale near 1, and Eq. 10 counts its residuals, shift and scale "
                  "(by the value it moves) in its effective range, so that it cannot decide alone which primitive "
                  "explains the movement (0: off, as printed)"),
    ParameterSpec("fit_prior_linear_beyond", 0.8047, 1e-2, FIT_PRIOR_QUADRATIC,
                  "standard deviations c beyond which the cost of the prior of the fit (Eq. 8) grows linearly, not "
                  "quadratically (pseudo-Huber, convex: with the Gaussian fit_prior_dof one minimum); small, the "
                  "evidence overrules a narrow prior smoothly; the upper end is the quadratic cost"),
    ParameterSpec("noise_base", 0.052, 1e-4, 10.0,
                  "standard deviation of the most recent via-point, as a fraction of each DoF's range "
                  "(sqrt of r1 in Eq. 15)"),
    ParameterSpec("noise_growth", 1.3658, 0.0, 1000.0,
                  "growth rate r2 of the via-point variance with age in phase (Eq. 15)"),
    ParameterSpec("scale_prior_std", 0.5, 1e-3, 1e3,
                  "standard deviation of the prior p(X'_n) on the scale u_n around 1 (Eq. 10; the paper's "
                  "uniform prior is the upper end)"),
    ParameterSpec("shift_prior_std", 0.052, 1e-3, 1e3,
                  "standard deviation of the prior p(X'_n) on the shift v_n around 0, as a fraction of each "
                  "DoF's range (Eq. 10; the paper's uniform prior is the upper end)"),
    ParameterSpec("target_noise", 0.007, 1e-4, 10.0,
                  "standard deviation of the target-weight estimate, as a fraction of each DoF's range "
                  "(sigma_w-hat of Eq. 11)"),
)

#: The calibration layer (:mod:`.calibration`), the same for both methods. Off by default: the core's
#: default is each method as published; the tools turn it on (:data:`TOOL_DEFAULTS`).
_CALIBRATION = (
    ParameterSpec("calibration", False, 0, 1,
                  "scale the predicted variance, per DoF and growing with how far ahead, by what the movement's "
                  "own samples said of the earlier predictions; the mean is never changed", boolean=True),
    ParameterSpec("calibration_forgetting", 0.99, 0.5, 1.0,
                  "forgetting factor of the calibration's statistics of standardized errors, per 1 % of phase"),
    ParameterSpec("calibration_prior_weight", 30.0, 0.0, 10000.0,
                  "weight of the calibration's prior (the raw variance), in standardized errors of one sample "
                  "per 1 % of phase"),
)

PARAMETERS: Mapping[Method, tuple] = {
    Method.LIBRARY: _LIBRARY + _COMMON + _CALIBRATION,
    Method.BASELINE: _COMMON + _CALIBRATION,
}

#: Values the tools use where the core's default is the method as published: the command line
#: (``evaluate``, ``experiments``, ``benchmark lasa``) applies them under the user's parameters.
TOOL_DEFAULTS: Mapping[str, object] = {"calibration": True}


def validate_parameters(method: str, values: Mapping, current: Mapping | None = None) -> dict:
    """Merge ``values`` into ``current`` (default: the defaults) after checking every one.

    Raises ValueError for an unknown parameter or a value out of range; nothing
    is changed unless every value is valid.
    """
    specs = {spec.name: spec for spec in PARAMETERS[method]}
    return merge_validated(specs, values, current,
                           f"unknown parameter '{{name}}' for method '{method}' (known: {', '.join(sorted(specs))})")


def merge_validated(specs: Mapping[str, ParameterSpec], values: Mapping, current: Mapping | None,
                    unknown: str) -> dict:
    """``values`` merged into ``current`` (default: the specs' defaults), each checked by its spec.

    ``unknown`` is the message of a name ``specs`` lacks, with ``{name}`` where the name goes.
    """
    merged = dict(current) if current is not None else {name: spec.default for name, spec in specs.items()}
    for name, value in values.items():
        if name not in specs:
            raise ValueError(unknown.format(name=name))
        merged[name] = specs[name].validate(value)
    return merged


def method_parameters(params: Mapping) -> dict:
    """Split one mapping of predictor parameters into each method's own.

    A name is passed to every method that has it (``observation_noise`` and
    ``horizon`` to both); a name no method has raises ValueError.
    """
    known = {method: {spec.name for spec in specs} for method, specs in PARAMETERS.items()}
    everything = set().union(*known.values())
    unknown = sorted(set(params) - everything)
    if unknown:
        raise ValueError(f"unknown parameter(s) {', '.join(unknown)} (known: {', '.join(sorted(everything))})")
    return {method: {name: value for name, value in params.items() if name in names}
            for method, names in known.items()}

