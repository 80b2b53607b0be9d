"""A broad generated benchmark (``promp-predictor benchmark synthetic``).

Three generated libraries (:data:`LIBRARIES`: 1-D and 3-D, 2 to 6 primitives, demonstrations with
and without amplitude variation) and, per library, test movements made from draws of a primitive's
own weight distribution, w ~ N(mu_w, Sigma_w), transformed (:data:`TRANSFORMS`): scaled, shifted,
both, played at a warped phase, with added white noise, or blended with a draw of another
primitive. Both predictors are fed every movement with its true phase and scored at 25, 50 and
75 % observed, per case and per group (a library and a transform): the mean errors, the
library/baseline ratio, the worst case, the coverage of the +-2 sd band and, where a movement is
one primitive's draw scaled and shifted, the library method's fitted scale u_n and shift v_n of
that primitive against the truth.

Two splits (:class:`Split`) share the recipe and nothing else: ``tune`` builds its libraries with
seed 0 and ``held-out`` with seed 1, and every case's seed carries its split, so a search run on
``tune`` never sees a held-out library, draw or noise sample.
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path

import numpy as np
from tqdm import tqdm

from .bench.core_timing import synthetic_demos
from .cli_support import UsageError, load_params_file, write_json_atomically
from .core import METHODS, Method, ProMPLibrary, make_predictor
from .core.evaluation import observed_index
from .core.metrics import mahalanobis_error, mean_distance
from .core.parameters import method_parameters
from .experiments import BAND_SIGMAS, N_BASIS, N_SAMPLES, fit_convergence_figure, paper_setup, run_trajectory

FRACTIONS = (0.25, 0.5, 0.75)
#: A case whose library/baseline mean-distance ratio exceeds this is counted in the summary.
RATIO_LIMIT = 1.5
#: Cases per library and transform of ``benchmark synthetic`` (about 30 s of CPU time per split).
DEFAULT_CASES = 4
#: Demonstrations per primitive of the generated libraries.
DEMOS_PER_PRIMITIVE = 10
#: Standard deviation of the log gain of each demonstration in the library with amplitude variation.
AMPLITUDE_SPREAD = 0.2


class Split(StrEnum):
    """The two disjoint halves of the benchmark: one to tune on, one to check on."""

    TUNE = "tune"
    HELD_OUT = "held-out"


#: Seed of every library of a split.
LIBRARY_SEEDS = {Split.TUNE: 0, Split.HELD_OUT: 1}
#: Leading digit of every case seed of a split (see :func:`case_seed`).
SPLIT_CODES = {Split.TUNE: 1, Split.HELD_OUT: 2}
#: Case seeds are SPLIT_CODE * 10^7 + library * 10^5 + transform * 10^3 + case index.
MAX_CASES = 999


# ------------------------------------------------------------------ libraries
def paper_library(seed: int) -> ProMPLibrary:
    """The two 1-D bell primitives of :func:`experiments.paper_setup` (amplitudes vary by 3 %)."""
    return paper_setup(seed)[0]


def bump_library(seed: int, n_primitives: int, n_dofs: int, amplitude_spread: float) -> ProMPLibrary:
    """Primitives of :func:`bench.core_timing.synthetic_demos` (sums of bumps and a ramp per DoF).

    With ``amplitude_spread`` > 0 every demonstration is also multiplied by exp(N(0, spread^2)), one
    gain for all its DoFs: the same movement made bigger or smaller.
    """
    rng = np.random.default_rng(seed)
    demos, _, _ = synthetic_demos(n_primitives, n_dofs, rng, n_demos=DEMOS_PER_PRIMITIVE, n_samples=N_SAMPLES)
    if amplitude_spread > 0:
        demos = {name: [np.exp(amplitude_spread * rng.standard_normal()) * demo for demo in group]
                 for name, group in demos.items()}
    return ProMPLibrary.train(demos, n_basis=N_BASIS)


@dataclass(frozen=True)
class LibraryRecipe:
    """How to build one of the benchmark's libraries from a seed."""

    description: str
    build: Callable[[int], ProMPLibrary]


LIBRARIES = {
    "paper_1d": LibraryRecipe("1-D, 2 bell primitives (experiments.paper_setup), amplitudes vary by 3 %",
                              paper_library),
    "bumps_3d": LibraryRecipe("3-D, 4 primitives of bumps and ramps, demo gains vary by 5 %",
                              functools.partial(bump_library, n_primitives=4, n_dofs=3, amplitude_spread=0.0)),
    "varied_3d": LibraryRecipe(f"3-D, 6 primitives of bumps and ramps, demo gains vary by "
                               f"exp(N(0, {AMPLITUDE_SPREAD:g}^2))",
                               functools.partial(bump_library, n_primitives=6, n_dofs=3,
                                                 amplitude_spread=AMPLITUDE_SPREAD)),
}


# ----------------------------------------------------------------- transforms
class Family(StrEnum):
    """Kinds of test movement; the first two are in the library, the others are novel."""

    IN_LIBRARY = "in_library"
    NOISE = "noise"
    SCALE = "scale"
    SHIFT = "shift"
    SCALE_SHIFT = "scale_shift"
    WARP = "warp"
    MIXTURE = "mixture"


IN_LIBRARY_FAMILIES = (Family.IN_LIBRARY, Family.NOISE)


@dataclass(frozen=True)
class Transform:
    """How a test movement is made from draws x_n(z) = Psi(z) w of primitives.

    ``scale * (mixture * x_i(z^warp) + (1 - mixture) * x_j(z^warp)) + shift * range + noise``,
    with ``range`` each DoF's range in the library (:meth:`ProMPLibrary.data_scale`), x_i a draw of
    the case's primitive, x_j one of another primitive, and white noise of ``noise * range``.
    """

    name: str
    family: Family
    scale: float = 1.0
    shift: float = 0.0
    warp: float = 1.0
    noise: float = 0.0
    mixture: float = 1.0

    @property
    def is_scaled_copy(self) -> bool:
        """One primitive's draw, at its own phase, scaled and shifted: its u_n, v_n have a true value."""
        return self.warp == 1.0 and self.mixture == 1.0

    def description(self) -> str:
        term = "x_i" if self.mixture == 1.0 else f"({self.mixture:g} x_i + {1.0 - self.mixture:g} x_j)"
        if self.scale != 1.0:
            term = f"{self.scale:g} {term}"
        if self.shift:
            term += f" {'+' if self.shift > 0 else '-'} {abs(self.shift):g} range"
        if self.warp != 1.0:
            term += f", at phase z^{self.warp:g}"
        if self.noise:
            term += f", + white noise of {self.noise:.0%} of range"
        return term


TRANSFORMS = (
    Transform("in_library", Family.IN_LIBRARY),
    Transform("noise_1%", Family.NOISE, noise=0.01),
    Transform("noise_3%", Family.NOISE, noise=0.03),
    *(Transform(f"scale_{s:g}", Family.SCALE, scale=s) for s in (0.5, 0.75, 1.5, 2.0)),
    *(Transform(f"shift_{b:+g}", Family.SHIFT, shift=b) for b in (-1.0, -0.5, 0.5, 1.0)),
    Transform("scale_1.5_shift_+0.5", Family.SCALE_SHIFT, scale=1.5, shift=0.5),
    Transform("scale_0.75_shift_-1", Family.SCALE_SHIFT, scale=0.75, shift=-1.0),
    Transform("warp_0.7", Family.WARP, warp=0.7),
    Transform("warp_1.4", Family.WARP, warp=1.4),
    Transform("mixture_0.5", Family.MIXTURE, mixture=0.5),
    Transform("mixture_0.7", Family.MIXTURE, mixture=0.7),
)


# ---------------------------------------------------------------------- cases
@dataclass(frozen=True)
class Case:
    """One test movement.

    Attributes
    ----------
    name : str
        ``library/transform/#index``.
    library : str
        Key of :data:`LIBRARIES`.
    transform : Transform
    seed : int
        Seed of every random draw of the case (:func:`case_seed`).
    primitive : int
        Index of the primitive whose draw the movement is made of (x_i).
    other : int or None
        Index of the primitive blended in (x_j), for mixtures.
    weights : tuple of ndarray (D, M)
        The drawn weights of x_i (and of x_j).
    values : ndarray, shape (N_SAMPLES, D)
        The movement, sample k at phase k / (N_SAMPLES - 1).
    clean : ndarray, shape (N_SAMPLES, D)
        The same without the noise.
    """

    name: str
    library: str
    transform: Transform
    seed: int
    primitive: int
    other: int | None
    weights: tuple
    values: np.ndarray
    clean: np.ndarray


def case_seed(split: Split, library_index: int, transform_index: int, case_index: int) -> int:
    """The seed of one case: distinct for every split, library, transform and index up to :data:`MAX_CASES`."""
    if not 0 <= case_index < MAX_CASES:
        raise ValueError(f"case index must be in [0, {MAX_CASES}), got {case_index}")
    return ((SPLIT_CODES[split] * 100 + library_index) * 100 + transform_index) * 1000 + case_index


def draw_weights(library: ProMPLibrary, primitive: int, rng: np.random.Generator) -> np.ndarray:
    """Weights (D, M) drawn from the primitive's N(mu_w, Sigma_w), cross-DoF correlations kept."""
    promp = library.primitives[primitive]
    factor = np.linalg.cholesky(promp.covariance)
    return (promp.mean.reshape(-1) + factor @ rng.standard_normal(factor.shape[0])).reshape(promp.mean.shape)


def make_case(name: str, library_name: str, library: ProMPLibrary, transform: Transform, seed: int,
              primitive: int) -> Case:
    """The movement of ``transform`` from draws seeded by ``seed`` (see :class:`Transform`)."""
    rng = np.random.default_rng(seed)
    phase = np.linspace(0.0, 1.0, N_SAMPLES)
    psi = library.basis(phase ** transform.warp)
    weights = [draw_weights(library, primitive, rng)]
    other = None
    if transform.mixture < 1.0:
        if len(library) < 2:
            raise ValueError(f"a mixture needs two primitives; library {library_name!r} has one")
        other = int((primitive + rng.integers(1, len(library))) % len(library))
        weights.append(draw_weights(library, other, rng))
    blend = transform.mixture * (psi @ weights[0].T)
    if other is not None:
        blend = blend + (1.0 - transform.mixture) * (psi @ weights[1].T)
    value_range = library.data_scale()
    clean = transform.scale * blend + transform.shift * value_range
    values = clean + rng.normal(0.0, 1.0, clean.shape) * (transform.noise * value_range)
    return Case(name=name, library=library_name, transform=transform, seed=seed, primitive=primitive, other=other,
                weights=tuple(weights), values=values, clean=clean)


def build_cases(split: Split, library_name: str, library: ProMPLibrary, n_cases: int = DEFAULT_CASES,
                transforms: Sequence[Transform] = TRANSFORMS) -> list:
    """``n_cases`` cases of every transform on one library; case k of transform t draws primitive (k + t) mod N."""
    library_index = list(LIBRARIES).index(library_name)
    return [make_case(f"{library_name}/{transform.name}/#{k}", library_name, library, transform,
                      case_seed(split, library_index, t, k), primitive=(k + t) % len(library))
            for t, transform in enumerate(transforms) for k in range(n_cases)]


def split_libraries(split: Split, names: Sequence[str] = tuple(LIBRARIES)) -> dict:
    """The libraries ``names`` of ``split``, built with its seed."""
    unknown = [name for name in names if name not in LIBRARIES]
    if unknown:
        raise ValueError(f"unknown library {unknown[0]!r} (libraries: {', '.join(LIBRARIES)})")
    return {name: LIBRARIES[name].build(LIBRARY_SEEDS[split]) for name in names}


def true_scale_shift(case: Case, library: ProMPLibrary) -> tuple[np.ndarray, np.ndarray]:
    """The (u, v) per DoF that best make the primitive's mean the case's clean movement (least squares).

    For a draw x_i transformed to ``s x_i + b``: s (u0, v0) + (0, b), where (u0, v0) is the draw's
    own scale and shift with respect to the mean.
    """
    phase = np.linspace(0.0, 1.0, N_SAMPLES)
    mean, _ = library.primitives[case.primitive].trajectory(library.basis, phase)
    scale, shift = np.empty(library.n_dofs), np.empty(library.n_dofs)
    for d in range(library.n_dofs):
        design = np.column_stack([mean[:, d], np.ones(N_SAMPLES)])
        scale[d], shift[d] = np.linalg.lstsq(design, case.clean[:, d], rcond=None)[0]
    return scale, shift


# ---------------------------------------------------------- fit convergence
#: The constructed movements of :func:`fit_convergence`: a primitive's mean scaled by s and shifted by
#: b ranges, as (s, b).
CONVERGENCE_TRANSFORMS = ((0.5, 0.0), (2.0, 0.0), (1.0, -1.0), (1.0, 1.0), (1.5, 0.5), (0.75, -1.0))


def fit_convergence(library: ProMPLibrary, primitive: int = 0, params: Mapping | None = None,
                    transforms: Sequence[tuple] = CONVERGENCE_TRANSFORMS) -> dict:
    """The library method's u_n, v_n of ``primitive`` after every sample of its mean, scaled and shifted.

    The movement of (s, b) is s E[X_n(z)] + b range, N_SAMPLES samples at their true phase, so the
    truth is u* = s and v* = b range exactly, for every DoF.

    Returns
    -------
    dict
        ``phase`` (N_SAMPLES,) and ``cases``: per (s, b), ``scale`` and ``shift_of_range`` (the truth),
        ``u`` and ``v_of_range`` after every sample, each (N_SAMPLES, D).
    """
    phase = np.linspace(0.0, 1.0, N_SAMPLES)
    mean, _ = library.primitives[primitive].trajectory(library.basis, phase)
    value_range = library.data_scale()
    predictor = make_predictor(Method.LIBRARY, library, **method_parameters(params or {})[Method.LIBRARY])
    cases = []
    for scale, shift in transforms:
        run = run_trajectory(predictor, scale * mean + shift * value_range)
        cases.append({"scale": scale, "shift_of_range": shift,
                      "u": np.array([p.scale[primitive] for p in run.predictions]),
                      "v_of_range": np.array([p.shift[primitive] for p in run.predictions]) / value_range})
    return {"phase": phase, "cases": cases}


# -------------------------------------------------------------------- scoring
def band_coverage(prediction, phase, truth) -> float:
    """Share of the unobserved remainder's values (every DoF) inside the mean +- BAND_SIGMAS sd."""
    phase = np.asarray(phase, dtype=float)
    truth = np.asarray(truth, dtype=float).reshape(len(phase), -1)
    later = phase > prediction.observed_phase
    mean, variance = prediction.evaluate(phase[later])
    return float(np.mean(np.abs(truth[later] - mean) <= BAND_SIGMAS * np.sqrt(variance)))


#: What is scored of each prediction over the unobserved remainder, per case and fraction, and averaged
#: per group: ``score(prediction, phase, truth) -> float``.
SCORES = {"mean_distance": mean_distance, "mahalanobis": mahalanobis_error, "coverage_2sd": band_coverage}


def score_case(case: Case, library: ProMPLibrary, predictors: Mapping) -> dict:
    """Both methods' :data:`SCORES` at :data:`FRACTIONS`, their ratio and the library method's fit.

    Returns
    -------
    dict
        ``name``, ``seed``, ``primitive`` (and ``other``), ``errors`` (method -> score -> one value
        per fraction), ``ratio`` (library/baseline mean distance per fraction) and, for scaled copies,
        ``fit``: the fitted and true u_n, v_n of the case's primitive per fraction and DoF, v_n also
        as a fraction of each DoF's range.
    """
    phase = np.linspace(0.0, 1.0, N_SAMPLES)
    stops = [observed_index(N_SAMPLES, f) for f in FRACTIONS]
    runs = {method: run_trajectory(predictor, case.values) for method, predictor in predictors.items()}
    errors = {method: {score: [fn(runs[method].predictions[k], phase, case.values) for k in stops]
                       for score, fn in SCORES.items()} for method in predictors}
    record = {"name": case.name, "library": case.library, "transform": case.transform.name, "seed": case.seed,
              "primitive": library.names[case.primitive],
              "other": None if case.other is None else library.names[case.other],
              "errors": errors,
              "ratio": [a / b for a, b in zip(errors[Method.LIBRARY]["mean_distance"],
                                               errors[Method.BASELINE]["mean_distance"])]}
    if case.transform.is_scaled_copy:
        value_range = library.data_scale()
        true_scale, true_shift = true_scale_shift(case, library)
        fitted = [runs[Method.LIBRARY].predictions[k] for k in stops]
        scale = np.array([p.scale[case.primitive] for p in fitted])            # (fractions, D)
        shift = np.array([p.shift[case.primitive] for p in fitted])
        record["fit"] = {
            "true_scale": true_scale.tolist(), "true_shift": true_shift.tolist(),
            "scale": scale.tolist(), "shift": shift.tolist(),
            "true_shift_of_range": (true_shift / value_range).tolist(),
            "shift_of_range": (shift / value_range).tolist(),
            "scale_error": np.mean(np.abs(scale - true_scale) / np.abs(true_scale), axis=1).tolist(),
            "shift_error": np.mean(np.abs(shift - true_shift) / value_range, axis=1).tolist(),
        }
    return record


def _geometric_mean(ratios) -> list:
    return np.exp(np.mean(np.log(np.asarray(ratios)), axis=0)).tolist()


def _worst(records) -> list:
    """Per fraction, the case with the highest ratio."""
    ratios = np.array([r["ratio"] for r in records])
    return [{"case": records[i]["name"], "ratio": float(ratios[i, f])}
            for f, i in enumerate(np.argmax(ratios, axis=0))]


def group_summary(records: Sequence[Mapping], transform: Transform) -> dict:
    """Per group: each method's mean of every score, the ratios, the worst case and the mean fit."""
    means = {method: {score: np.mean([r["errors"][method][score] for r in records], axis=0).tolist()
                      for score in SCORES} for method in METHODS}
    summary = {"family": transform.family.value, "cases": len(records), **means,
               "ratio": (np.array(means[Method.LIBRARY]["mean_distance"])
                         / np.array(means[Method.BASELINE]["mean_distance"])).tolist(),
               "geometric_mean_ratio": _geometric_mean([r["ratio"] for r in records]),
               "worst": _worst(records)}
    if transform.is_scaled_copy:
        fits = [r["fit"] for r in records]

        def mean(key):
            """The mean over cases and DoFs: one value, or one per fraction."""
            return np.mean([np.mean(fit[key], axis=-1) for fit in fits], axis=0).tolist()

        summary["fit"] = {"true_scale": mean("true_scale"), "scale": mean("scale"),
                          "true_shift_of_range": mean("true_shift_of_range"), "shift_of_range": mean("shift_of_range"),
                          "scale_error": np.mean([fit["scale_error"] for fit in fits], axis=0).tolist(),
                          "shift_error": np.mean([fit["shift_error"] for fit in fits], axis=0).tolist()}
    return summary


def overall_summary(records: Sequence[Mapping]) -> dict:
    """Geometric-mean ratios of the in-library and the novel cases, the worst case, the cases over RATIO_LIMIT."""
    families = {t.name: t.family for t in TRANSFORMS}
    in_library = [r["ratio"] for r in records if families[r["transform"]] in IN_LIBRARY_FAMILIES]
    novel = [r["ratio"] for r in records if families[r["transform"]] not in IN_LIBRARY_FAMILIES]
    return {"cases": len(records),
            "in_library_geometric_mean_ratio": _geometric_mean(in_library),
            "novel_geometric_mean_ratio": _geometric_mean(novel),
            "worst": _worst(records),
            "cases_over_limit": np.sum(np.array([r["ratio"] for r in records]) > RATIO_LIMIT, axis=0).tolist()}


def run_benchmark(split: Split | str = Split.HELD_OUT, n_cases: int = DEFAULT_CASES,
                  libraries: Sequence[str] = tuple(LIBRARIES), params: Mapping | None = None,
                  progress: bool = True) -> dict:
    """Score both methods on every case of ``split``.

    Parameters
    ----------
    split : Split or str
        ``tune`` or ``held-out``.
    n_cases : int
        Cases per library and transform, 1 to :data:`MAX_CASES`.
    libraries : sequence of str
        Keys of :data:`LIBRARIES`.
    params : mapping, optional
        Predictor parameters (each method takes the ones it has).
    progress : bool
        Show a progress bar on stderr.

    Returns
    -------
    dict
        The set-up (``split``, ``cases_per_group``, ``fractions``, ``parameters``, ``libraries``,
        ``transforms``), ``cases`` (:func:`score_case` of each), ``groups`` (library -> transform ->
        :func:`group_summary`) and ``summary`` (each library and ``all`` -> :func:`overall_summary`).
    """
    if split not in tuple(Split):
        raise ValueError(f"split must be one of {', '.join(Split)}, got {split!r}")
    split = Split(split)
    if not 1 <= n_cases <= MAX_CASES:
        raise ValueError(f"cases per group must be in [1, {MAX_CASES}], got {n_cases}")
    if not libraries:
        raise ValueError("give at least one library")
    per_method = method_parameters(params or {})
    built = split_libraries(split, libraries)
    records, groups, predictors = [], {}, {}
    total = len(built) * len(TRANSFORMS) * n_cases
    with tqdm(total=total, desc=f"synthetic {split}", unit="case", file=sys.stderr, disable=not progress) as bar:
        for name, library in built.items():
            predictors = {method: make_predictor(method, library, **per_method[method]) for method in METHODS}
            cases = build_cases(split, name, library, n_cases)
            scored = []
            for case in cases:
                bar.set_postfix_str(case.name)
                scored.append(score_case(case, library, predictors))
                bar.update()
            groups[name] = {t.name: group_summary([r for r in scored if r["transform"] == t.name], t)
                            for t in TRANSFORMS}
            records += scored
    summary = {name: overall_summary([r for r in records if r["library"] == name]) for name in built}
    summary["all"] = overall_summary(records)
    return {
        "split": split.value, "cases_per_group": n_cases, "n_samples": N_SAMPLES, "fractions": list(FRACTIONS),
        "ratio_limit": RATIO_LIMIT,
        "parameters": {method: dict(p.params) for method, p in predictors.items()},
        "libraries": {name: {"description": LIBRARIES[name].description, "seed": LIBRARY_SEEDS[split],
                             "n_dofs": library.n_dofs, "primitives": list(library.names),
                             "range": library.data_scale().tolist()} for name, library in built.items()},
        "transforms": {t.name: {"family": t.family.value, "description": t.description()} for t in TRANSFORMS},
        "cases": records, "groups": groups, "summary": summary,
    }


# ----------------------------------------------------------------------- text
def _cells(values, width=7, digits=2) -> str:
    return "".join(f"{v:>{width}.{digits}f}" for v in values)


def report_text(report: Mapping) -> str:
    """Readable tables of a :func:`run_benchmark` report: errors, fits, coverage, then the summary."""
    fractions = "/".join(f"{f:.0%}".rstrip("%") for f in report["fractions"]) + " %"
    width = max(len(t) for t in report["transforms"]) + 2
    lines = [f"benchmark synthetic, split {report['split']}: {report['cases_per_group']} cases per library and "
             f"transform; mean distance over the unobserved remainder at {fractions} observed, in the "
             f"library's units; ratio = library / baseline (of the group means); worst = the case with the "
             f"highest ratio"]
    for name, library in report["libraries"].items():
        lines.append(f"  {name}: {library['description']}; range {np.round(library['range'], 3).tolist()}")
    header = (f"{'library':<11}{'transform':<{width}}{'library method':>21}{'baseline':>21}{'ratio':>21}"
              f"{'worst at ' + str(round(100 * report['fractions'][-1])) + ' %':>32}")
    lines += ["", header]
    for name, groups in report["groups"].items():
        for transform, group in groups.items():
            worst = group["worst"][-1]
            lines.append(f"{name:<11}{transform:<{width}}{_cells(group['library']['mean_distance'], digits=3)}"
                         f"{_cells(group['baseline']['mean_distance'], digits=3)}{_cells(group['ratio'])}"
                         f"{worst['ratio']:>8.2f} {worst['case'].rsplit('/', 1)[-1]:<4}")
    lines += ["", f"the library method's fit of the case's primitive at {fractions} observed (truth: the least-"
                  "squares u, v of the clean movement on the primitive's mean; v as a fraction of the range)",
              f"{'library':<11}{'transform':<{width}}{'u true':>7}{'u fitted':>21}{'v true':>8}{'v fitted':>21}"
              f"{'|u - u*| / u*':>21}{'|v - v*| / range':>21}"]
    for name, groups in report["groups"].items():
        for transform, group in groups.items():
            if "fit" not in group:
                continue
            fit = group["fit"]
            lines.append(f"{name:<11}{transform:<{width}}{fit['true_scale']:>7.2f}{_cells(fit['scale'])}"
                         f"{fit['true_shift_of_range']:>8.2f}{_cells(fit['shift_of_range'])}"
                         f"{_cells(fit['scale_error'])}{_cells(fit['shift_error'])}")
    lines += ["", f"coverage of the +-{BAND_SIGMAS:g} sd band over the unobserved remainder at {fractions} observed "
                  "(share of values inside; 0.95 when calibrated)",
              f"{'library':<11}{'transform':<{width}}{'library method':>21}{'baseline':>21}"]
    for name, groups in report["groups"].items():
        for transform, group in groups.items():
            lines.append(f"{name:<11}{transform:<{width}}{_cells(group['library']['coverage_2sd'])}"
                         f"{_cells(group['baseline']['coverage_2sd'])}")
    lines += ["", f"summary: geometric mean over cases of the ratio at {fractions} observed; cases with a "
                  f"ratio over {report['ratio_limit']:g}",
              f"{'scope':<11}{'cases':>6}{'in library':>21}{'novel':>21}{'over limit':>15}   worst case per fraction"]
    for scope, summary in report["summary"].items():
        worst = ", ".join(f"{w['case']} {w['ratio']:.2f}" for w in summary["worst"])
        lines.append(f"{scope:<11}{summary['cases']:>6}{_cells(summary['in_library_geometric_mean_ratio'])}"
                     f"{_cells(summary['novel_geometric_mean_ratio'])}"
                     f"{'/'.join(map(str, summary['cases_over_limit'])):>15}   {worst}")
    return "\n".join(lines)


# ------------------------------------------------------------------------ CLI
def _library_list(text: str) -> tuple:
    names = tuple(part.strip() for part in text.split(",") if part.strip())
    if not names:
        raise UsageError("--libraries: give at least one library")
    unknown = [name for name in names if name not in LIBRARIES]
    if unknown:
        raise UsageError(f"--libraries: unknown library {unknown[0]!r} (libraries: {', '.join(LIBRARIES)})")
    return names


def cmd_synthetic(args) -> int:
    """``promp-predictor benchmark synthetic``: see :func:`run_benchmark`."""
    if not 1 <= args.cases <= MAX_CASES:
        raise UsageError(f"--cases must be in [1, {MAX_CASES}], got {args.cases}")
    libraries = _library_list(args.libraries)
    if args.json and not Path(args.json).absolute().parent.is_dir():
        raise UsageError(f"--json: folder {Path(args.json).absolute().parent} does not exist")
    params = load_params_file(args.params, predictor_only=True) if args.params else {}
    if args.fit_figure and not Path(args.fit_figure).absolute().parent.is_dir():
        raise UsageError(f"--fit-figure: folder {Path(args.fit_figure).absolute().parent} does not exist")
    report = run_benchmark(args.split, n_cases=args.cases, libraries=libraries, params=params)
    print(report_text(report))
    if args.json:
        write_json_atomically(args.json, report)
        print(f"wrote {args.json}")
    if args.fit_figure:
        built = split_libraries(args.split, libraries)
        fit_convergence_figure(args.fit_figure, {name: fit_convergence(library, params=params)
                                                 for name, library in built.items()})
        print(f"wrote {args.fit_figure}")
    return 0


def register(benchmark_kinds) -> None:
    """Add ``synthetic`` to the subcommands of ``benchmark`` (the subparsers action :func:`lasa.register` makes)."""
    parser = benchmark_kinds.add_parser(
        "synthetic", help="generated libraries and scaled, shifted, warped, noisy and blended movements",
        description="Generate three libraries (1-D and 3-D, 2-6 primitives, with and without amplitude "
                    "variation) and test movements drawn from their primitives, then scaled, shifted, "
                    "warped in phase, made noisy or blended; report both methods' errors at 25/50/75 % "
                    "observed per case and group, the worst cases, the band coverage and the library "
                    "method's fitted scale and shift against the truth.")
    parser.add_argument("--split", choices=tuple(Split), default=Split.HELD_OUT.value,
                        help="tune: the libraries and cases to tune on; held-out: others made the same way "
                             "(default held-out)")
    parser.add_argument("--cases", type=int, default=DEFAULT_CASES,
                        help=f"cases per library and transform (default {DEFAULT_CASES}; "
                             f"{len(LIBRARIES) * len(TRANSFORMS)} groups)")
    parser.add_argument("--libraries", default=",".join(LIBRARIES),
                        help=f"comma-separated libraries (default {','.join(LIBRARIES)})")
    parser.add_argument("--params", help="YAML mapping of predictor parameters (each method takes the ones it has)")
    parser.add_argument("--json", help="also write the report here")
    parser.add_argument("--fit-figure",
                        help="also write a PNG of the fitted u_n, v_n after every sample against the truth, "
                             "on each library's first primitive scaled and shifted (synthetic.fit_convergence)")
    parser.set_defaults(func=cmd_synthetic)
