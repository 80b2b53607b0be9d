"""The paper's Sec. IV on a reconstruction of its two 1-D primitives and test trajectories Tr1-Tr8.

The paper gives its primitives and trajectories only as figures. :func:`paper_setup`
rebuilds them: two bell-shaped movements of different height, width and position
learnt from noisy demonstrations, and eight trajectories of growing novelty whose
Table I metrics are of the same order as the paper's. :func:`run_experiments`
runs both predictors on them and writes figures in the manner of the paper's
Figs. 2-4, its Table I and the errors (``promp-predictor experiments``).
"""

from __future__ import annotations

import sys
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from .cli_support import (
    UsageError,
    load_params_file,
    save_figure_atomically,
    write_json_atomically,
    write_text_atomically,
)
from .core import METHODS, ProMPLibrary, fit_weights, make_predictor, novelty
from .core.evaluation import band_table_text, observed_index, score_predictions, score_variants, summarize_scores
from .core.metrics import RELIABILITY_LEVELS, mahalanobis_error, mean_distance
from .core.parameters import TOOL_DEFAULTS, method_parameters
from .core.promp import DEFAULT_RIDGE

#: Samples of every test trajectory, uniform over phase [0, 1].
N_SAMPLES = 100
#: Demonstrations per primitive and basis functions of the reconstructed library.
N_DEMOS = 15
N_BASIS = 25
#: Standard deviation of the white sensor noise added to every demonstration sample.
DEMO_NOISE = 0.02
#: Every demonstration also deviates from its bell by smooth local noise: white noise
#: smoothed by a Gaussian kernel of this width in phase, scaled to this standard deviation.
DEMO_WANDER_STD = 0.1
DEMO_WANDER_LENGTH = 0.03

#: Each primitive's demonstrations are ``base + amplitude * exp(-(z - center)^2 / (2 width^2))``
#: with every shape parameter drawn from N(mean, std) per demonstration. The global
#: variation is kept small next to the local one on purpose: a primitive whose
#: demonstrations differ mainly by an offset (or a gain) learns that offset as a
#: principal direction of Sigma_w, and conditioning (Eq. 2) then extrapolates any
#: shift (or scaling), which would make Tr2 (Tr3) in-library for the baseline.
PRIMITIVE_SHAPES = {
    "primitive_1": {"base": (0.5, 0.02), "amplitude": (1.5, 0.05), "center": (0.4, 0.01), "width": (0.12, 0.005)},
    "primitive_2": {"base": (0.0, 0.02), "amplitude": (3.0, 0.05), "center": (0.65, 0.01), "width": (0.18, 0.005)},
}

#: How each test trajectory relates to the library (the paper's Sec. IV).
#: Short label (figure rows) and definition (Table I) of each trajectory.
TRAJECTORY_KINDS = {
    "Tr1": ("in-library", "a fresh demonstration of primitive 1"),
    "Tr2": ("shifted", "Tr1 + 2"),
    "Tr3": ("scaled", "1.7 x Tr1"),
    "Tr4": ("asymmetric", "asymmetric Gaussian, left width 0.08, right width 0.3"),
    "Tr5": ("shifted asymmetric", "Tr4 + 1.5"),
    "Tr6": ("combination", "0.6 x primitive 1 mean + 0.5 x primitive 2 mean"),
    "Tr7": ("inverted right side", "primitive 1's bell, its right-hand side mirrored about the peak"),
    "Tr8": ("periodic", "1 + 4 sin(4 pi z)"),
}
#: The trajectories the library knows; the others are novel (the groups of the band table and calibration.png).
IN_LIBRARY_TRAJECTORIES = ("Tr1",)
TR2_SHIFT = 2.0
TR3_SCALE = 1.7
TR5_SHIFT = 1.5
TR6_COEFFICIENTS = (0.6, 0.5)


def bump(phase, base, amplitude, center, width):
    """A Gaussian bell ``base + amplitude * exp(-(z - center)^2 / (2 width^2))``."""
    return base + amplitude * np.exp(-0.5 * ((phase - center) / width) ** 2)


def asymmetric_bump(phase, base, amplitude, center, left_width, right_width):
    """A Gaussian bell with different widths left and right of its peak."""
    width = np.where(phase < center, left_width, right_width)
    return bump(phase, base, amplitude, center, width)


def _demonstration(rng, shape, phase):
    """One noisy demonstration of a bell ``shape`` (see :data:`PRIMITIVE_SHAPES`)."""
    drawn = {key: rng.normal(mean, std) for key, (mean, std) in shape.items()}
    kernel = np.exp(-0.5 * ((phase[:, None] - phase[None, :]) / DEMO_WANDER_LENGTH) ** 2)
    kernel /= np.sqrt((kernel ** 2).sum(axis=1, keepdims=True))   # unit variance per sample
    wander = DEMO_WANDER_STD * (kernel @ rng.normal(0.0, 1.0, phase.size))
    return bump(phase, **drawn) + wander + rng.normal(0.0, DEMO_NOISE, phase.size)


def paper_setup(seed: int = 0):
    """The two-primitive library and Tr1-Tr8 of the paper's Sec. IV, rebuilt.

    Parameters
    ----------
    seed : int
        Seed of every random draw (demonstrations and Tr1): the same seed gives
        the same library and trajectories.

    Returns
    -------
    library : ProMPLibrary
        ``primitive_1`` and ``primitive_2``, each trained on :data:`N_DEMOS`
        noisy demonstrations (:data:`PRIMITIVE_SHAPES`) with :data:`N_BASIS`
        basis functions.
    trajectories : dict of str to ndarray, shape (N_SAMPLES,)
        Tr1-Tr8 (:data:`TRAJECTORY_KINDS`), sample k at phase k / (N_SAMPLES - 1).
    """
    rng = np.random.default_rng(seed)
    phase = np.linspace(0.0, 1.0, N_SAMPLES)
    demos = {name: [_demonstration(rng, shape, phase) for _ in range(N_DEMOS)]
             for name, shape in PRIMITIVE_SHAPES.items()}
    library = ProMPLibrary.train(demos, n_basis=N_BASIS)
    mean_1, mean_2 = (library[name].trajectory(library.basis, phase)[0][:, 0] for name in PRIMITIVE_SHAPES)

    tr1 = _demonstration(rng, PRIMITIVE_SHAPES["primitive_1"], phase)
    tr4 = asymmetric_bump(phase, base=0.5, amplitude=4.0, center=0.3, left_width=0.08, right_width=0.3)
    shape_1 = {key: mean for key, (mean, _) in PRIMITIVE_SHAPES["primitive_1"].items()}
    rising = bump(phase, **shape_1)
    peak = shape_1["base"] + shape_1["amplitude"]
    tr7 = np.where(phase < shape_1["center"], rising, 2.0 * peak - rising)
    trajectories = {
        "Tr1": tr1,
        "Tr2": tr1 + TR2_SHIFT,
        "Tr3": TR3_SCALE * tr1,
        "Tr4": tr4,
        "Tr5": tr4 + TR5_SHIFT,
        "Tr6": TR6_COEFFICIENTS[0] * mean_1 + TR6_COEFFICIENTS[1] * mean_2,
        "Tr7": tr7,
        "Tr8": 1.0 + 4.0 * np.sin(4.0 * np.pi * phase),
    }
    return library, trajectories


# --------------------------------------------------------------------------- running
#: Observed fractions of the error table (errors.json) and of each figure's columns.
ERROR_FRACTIONS = (0.25, 0.5, 0.75)
FIGURE_2_FRACTIONS = (0.25, 0.4, 0.5, 0.6, 0.75)
FIGURE_3_FRACTIONS = (0.3, 0.5, 0.7)
FIGURE_4_FRACTIONS = (0.25, 0.4, 0.5, 0.6, 0.75)
FIGURE_2_TRAJECTORIES = ("Tr1", "Tr2", "Tr3", "Tr4")
FIGURE_3_TRAJECTORIES = ("Tr5", "Tr6", "Tr7", "Tr8")
FIGURE_4_TRAJECTORIES = ("Tr2", "Tr4")


@dataclass
class Run:
    """One predictor fed one whole trajectory.

    Attributes
    ----------
    predictions : list of Prediction
        The prediction after each sample.
    observed : ndarray, shape (T - 1,)
        Observed fraction of the movement of ``predictions[:-1]``.
    mean_distance, mahalanobis : ndarray, shape (T - 1,)
        Errors of those predictions over the unobserved remainder.
    target_weights : dict of int to ndarray (D, M)
        The library predictor's online target weights after the samples asked for.
    """

    predictions: list
    observed: np.ndarray
    mean_distance: np.ndarray
    mahalanobis: np.ndarray
    target_weights: dict


def run_trajectory(predictor, values, keep_target_weights=()) -> Run:
    """Feed ``values`` (T,) sample by sample to a reset predictor and score every prediction.

    Parameters
    ----------
    predictor : LibraryPredictor or BaselinePredictor
    values : array_like, shape (T,) or (T, D)
        Sample k lies at phase k / (T - 1).
    keep_target_weights : iterable of int
        Sample indices after which to copy ``predictor.target_weights``
        (library predictor only).
    """
    x = np.asarray(values, dtype=float)
    x = x[:, None] if x.ndim == 1 else x
    phase = np.linspace(0.0, 1.0, x.shape[0])
    keep = set(keep_target_weights)
    predictor.reset()
    predictions, target_weights = [], {}
    for k in range(x.shape[0]):
        predictions.append(predictor.update(phase[k], x[k]))
        if k in keep:
            target_weights[k] = predictor.target_weights
    scored = predictions[:-1]
    return Run(predictions=predictions, observed=phase[:-1],
               mean_distance=np.array([mean_distance(p, phase, x) for p in scored]),
               mahalanobis=np.array([mahalanobis_error(p, phase, x) for p in scored]),
               target_weights=target_weights)


def novelty_table(library: ProMPLibrary, trajectories: Mapping, observation_noise: float) -> dict:
    """Table I: ``{primitive: {trajectory: {"n_d": [mean, std], "n_m": [mean, std]}}}``.

    ``observation_noise`` is the predictors' parameter (a fraction of each DoF's
    range in the library), the Sigma_o of Eq. 16.
    """
    variance = (observation_noise * library.data_scale()) ** 2
    table = {}
    for primitive in library.primitives:
        table[primitive.name] = {}
        for key, values in trajectories.items():
            phase = np.linspace(0.0, 1.0, len(values))
            metrics = novelty(primitive, library.basis, phase, values, variance)
            table[primitive.name][key] = {name: list(pair) for name, pair in metrics.items()}
    return table


def novelty_markdown(table: Mapping) -> str:
    """Table I as a Markdown table (mean ± std)."""
    keys = list(next(iter(table.values())))
    lines = ["| ProMP | metric | " + " | ".join(keys) + " |", "|---|---|" + "---|" * len(keys)]
    for name, row in table.items():
        for metric in ("n_d", "n_m"):
            cells = [f"{row[key][metric][0]:.2f} ± {row[key][metric][1]:.2f}" for key in keys]
            lines.append(f"| {name} | {metric} | " + " | ".join(cells) + " |")
    lines.append("")
    lines += [f"- {key}: {TRAJECTORY_KINDS[key][1]}" for key in keys if key in TRAJECTORY_KINDS]
    return "\n".join(lines) + "\n"


def error_table_text(errors: Mapping, fractions) -> str:
    """Both methods' errors side by side, one trajectory a line; then the band's coverage and CRPS."""
    columns = [f"{metric}@{f:g}" for metric in ("dist", "mahal") for f in fractions]
    header = f"{'trajectory':<12}{'method':<10}" + "".join(f"{c:>12}" for c in columns)
    lines = [header]
    for key in errors[METHODS[0]]:
        for method in METHODS:
            scores = errors[method][key]
            lines.append(f"{key:<12}{method:<10}"
                         + "".join(f"{v:>12.3f}" for v in scores["mean_distance"] + scores["mahalanobis"]))
    entries = [(key, method, errors[method][key]) for key in errors[METHODS[0]] for method in METHODS]
    entries += [(label, method, summarize_scores([errors[method][key] for key in keys]))
                for label, keys in trajectory_groups(errors[METHODS[0]]).items() for method in METHODS]
    lines += ["", "the band: fraction of the remainder within ±2 sd (cov2), its lowest over a group's trajectories "
              "(worst2), CRPS (lower is better)", band_table_text(entries, fractions, worst=True)]
    return "\n".join(lines)


def trajectory_groups(keys) -> dict:
    """``{"in library": [...], "novel": [...]}``: the trajectory keys of each group (empty groups left out)."""
    groups = {"in library": [k for k in keys if k in IN_LIBRARY_TRAJECTORIES],
              "novel": [k for k in keys if k not in IN_LIBRARY_TRAJECTORIES]}
    return {label: members for label, members in groups.items() if members}


def run_experiments(out_dir, seed: int = 0, params: Mapping | None = None, progress: bool = True) -> dict:
    """Run both methods on Tr1-Tr8 and write the figures, Table I and the errors to ``out_dir``.

    Parameters
    ----------
    out_dir : path
        Created if missing. Receives ``figure2.png``, ``figure3.png``,
        ``figure4.png``, ``calibration.png``, ``table1.md``, ``table1.json``
        and ``errors.json``.
    seed : int
        Seed of :func:`paper_setup`.
    params : mapping, optional
        Predictor parameters (see :func:`method_parameters`) over the tools'
        defaults (:data:`~.core.parameters.TOOL_DEFAULTS`: calibration on, so
        that the errors hold the raw and the calibrated band) and the core's.
    progress : bool
        Show a progress bar on stderr.

    Returns
    -------
    dict
        The content of ``errors.json``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    library, trajectories = paper_setup(seed)
    per_method = method_parameters({**TOOL_DEFAULTS, **(params or {})})
    predictors = {method: make_predictor(method, library, **per_method[method]) for method in METHODS}
    n_samples = len(next(iter(trajectories.values())))
    weight_snapshots = [observed_index(n_samples, f) for f in FIGURE_4_FRACTIONS]

    steps = len(METHODS) * len(trajectories) + 4
    with tqdm(total=steps, desc="experiments", unit="step", file=sys.stderr, disable=not progress) as bar:
        runs = {method: {} for method in METHODS}
        for method, predictor in predictors.items():
            for key, values in trajectories.items():
                bar.set_postfix_str(f"{method} {key}")
                keep = weight_snapshots if method == "library" and key in FIGURE_4_TRAJECTORIES else ()
                runs[method][key] = run_trajectory(predictor, values, keep)
                bar.update()
        stops = [observed_index(n_samples, f) for f in ERROR_FRACTIONS]
        phase = np.linspace(0.0, 1.0, n_samples)
        errors = {method: {key: score_predictions([run.predictions[i] for i in stops], phase, trajectories[key])
                           for key, run in runs[method].items()}
                  for method in METHODS}
        bar.set_postfix_str("figures")
        figure_2(out / "figure2.png", library, trajectories, runs)
        bar.update()
        figure_3(out / "figure3.png", library, trajectories, runs)
        bar.update()
        figure_4(out / "figure4.png", library, trajectories, runs)
        bar.update()
        reliability_figure(out / "calibration.png", {
            label: {method: [errors[method][key] for key in keys] for method in METHODS}
            for label, keys in trajectory_groups(trajectories).items()},
            f"Reliability on the paper reconstruction (seed {seed}), {', '.join(f'{f:.0%}' for f in ERROR_FRACTIONS)} "
            "observed")
        bar.update()

    observation_noise = predictors["library"].params["observation_noise"]
    table = novelty_table(library, trajectories, observation_noise)
    write_json_atomically(out / "table1.json", {
        "observation_noise": observation_noise, "trajectories": {k: v[1] for k, v in TRAJECTORY_KINDS.items()},
        "novelty": table})
    write_text_atomically(out / "table1.md", novelty_markdown(table))

    report = {"seed": seed, "fractions": list(ERROR_FRACTIONS),
              "parameters": {method: dict(p.params) for method, p in predictors.items()},
              "errors": errors,
              "groups": {label: {method: summarize_scores([errors[method][key] for key in keys]) for method in METHODS}
                         for label, keys in trajectory_groups(trajectories).items()}}
    write_json_atomically(out / "errors.json", report)
    return report


# --------------------------------------------------------------------------- figures
COLORS = {"library": "tab:blue", "baseline": "tab:red", "truth": "0.45", "ridge": "tab:orange",
          "now": "black"}
#: Primitive colors: green in Figs. 2 and 4 (as the paper), purple and yellow in Fig. 3.
PRIMITIVE_GREEN = ("tab:green", "tab:green")
PRIMITIVE_PURPLE_YELLOW = ("tab:purple", "goldenrod")
METHOD_LABELS = {"library": "library method (ours)", "baseline": "baseline (Dermy et al.)"}
#: Half-width of the plotted bands, in standard deviations.
BAND_SIGMAS = 2.0


def _figure(n_rows, n_cols, width_per_col=3.0, height_per_row=2.4):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(width_per_col * n_cols, height_per_row * n_rows + 0.8), layout="constrained")
    FigureCanvasAgg(figure)
    axes = figure.subplots(n_rows, n_cols, squeeze=False)
    return figure, axes


def _band(ax, phase, mean, variance, color, label=None, alpha=0.22):
    std = np.sqrt(variance)
    ax.fill_between(phase, mean - BAND_SIGMAS * std, mean + BAND_SIGMAS * std, color=color, alpha=alpha,
                    linewidth=0)
    ax.plot(phase, mean, color=color, linewidth=1.4, label=label)


def _primitives(ax, library, colors):
    phase = np.linspace(0.0, 1.0, 200)
    for primitive, color in zip(library.primitives, colors):
        mean, variance = primitive.trajectory(library.basis, phase)
        _band(ax, phase, mean[:, 0], variance[:, 0], color, alpha=0.15)


def _truth(ax, values, observed_phase):
    phase = np.linspace(0.0, 1.0, len(values))
    seen = phase <= observed_phase
    ax.plot(phase, values, color=COLORS["truth"], linewidth=1.2, linestyle=(0, (3, 2)))
    ax.plot(phase[seen], values[seen], color=COLORS["truth"], linewidth=2.2)
    ax.axvline(observed_phase, color=COLORS["now"], linewidth=0.9)


def _prediction_panel(ax, library, values, runs, methods, fraction, primitive_colors):
    index = observed_index(len(values), fraction)
    _primitives(ax, library, primitive_colors)
    for method in methods:
        prediction = runs[method].predictions[index]
        _band(ax, prediction.phase, prediction.mean[:, 0], prediction.variance[:, 0], COLORS[method])
    _truth(ax, values, runs[methods[0]].predictions[index].observed_phase)
    ax.set_xlim(0.0, 1.0)


def _limits(axes_row, values, library):
    """Same value range in every panel of a row: the truth and the primitives, with a margin."""
    phase = np.linspace(0.0, 1.0, 200)
    means = [p.trajectory(library.basis, phase)[0][:, 0] for p in library.primitives]
    low = min(np.min(values), *(np.min(m) for m in means))
    high = max(np.max(values), *(np.max(m) for m in means))
    margin = 0.25 * (high - low)
    for ax in axes_row:
        ax.set_ylim(low - margin, high + margin)


def _error_panel(ax, runs, methods, key):
    for method in methods:
        run = runs[method][key]
        ax.plot(run.observed[1:], run.mean_distance[1:], color=COLORS[method], linewidth=2.4)
        ax.plot(run.observed[1:], run.mahalanobis[1:], color=COLORS[method], linewidth=0.9)
    ax.set_yscale("log")
    ax.set_xlim(0.0, 1.0)
    ax.set_xlabel("observed fraction")
    ax.grid(True, which="major", alpha=0.3)


def _legend(figure, handles_labels, n_cols=None):
    handles, labels = zip(*handles_labels)
    figure.legend(handles, labels, loc="outside lower center", ncols=n_cols or len(labels), frameon=False)


def _line(color, **style):
    from matplotlib.lines import Line2D

    return Line2D([], [], color=color, **style)


def _patch(color):
    from matplotlib.patches import Patch

    return Patch(facecolor=color, alpha=0.35, edgecolor=color)


def _prediction_row(axes_row, library, key, values, runs, methods, fractions, primitive_colors, first, last):
    """A row of prediction panels, one per observed fraction, on a shared value range.

    The top row (``first``) gets the fractions as titles, the bottom one
    (``last``) the phase axis label; the first panel names the trajectory.
    """
    for ax, fraction in zip(axes_row, fractions):
        _prediction_panel(ax, library, values, runs, methods, fraction, primitive_colors)
        if first:
            ax.set_title(f"{fraction:.0%} observed")
        if last:
            ax.set_xlabel("phase z")
    _limits(axes_row, values, library)
    axes_row[0].set_ylabel(f"{key}: {TRAJECTORY_KINDS[key][0]}\nvalue")


def _common_legend_entries():
    """The legend entries every figure ends with: the trajectory, t_k and the two error curves."""
    return [
        (_line(COLORS["truth"], linewidth=2.2), "trajectory (observed solid)"),
        (_line(COLORS["now"], linewidth=0.9), "current phase t_k"),
        (_line("0.2", linewidth=2.4), "error: mean distance"),
        (_line("0.2", linewidth=0.9), "error: Mahalanobis (Eq. 16)"),
    ]


def figure_2(path, library, trajectories, runs):
    """Fig. 2: Tr1-Tr4, both methods' bands at 25-75 % observed and their errors."""
    keys = FIGURE_2_TRAJECTORIES
    figure, axes = _figure(len(keys), len(FIGURE_2_FRACTIONS) + 1)
    for row, key in enumerate(keys):
        _prediction_row(axes[row, :-1], library, key, trajectories[key], {m: runs[m][key] for m in METHODS},
                        METHODS, FIGURE_2_FRACTIONS, PRIMITIVE_GREEN, row == 0, row == len(keys) - 1)
        _error_panel(axes[row, -1], runs, METHODS, key)
        if row == 0:
            axes[row, -1].set_title("prediction error")
    _legend(figure, [
        (_patch(COLORS["library"]), METHOD_LABELS["library"]),
        (_patch(COLORS["baseline"]), METHOD_LABELS["baseline"]),
        (_patch("tab:green"), "library primitives"),
        *_common_legend_entries(),
    ])
    figure.suptitle(f"Fig. 2 reconstruction: predictions (mean ± {BAND_SIGMAS:g} sd) on Tr1-Tr4")
    save_figure_atomically(figure, path, dpi=100)


def figure_3(path, library, trajectories, runs):
    """Fig. 3: Tr5-Tr8, bands at 30/50/70 %, scale/shift and contributions over time, errors."""
    keys = FIGURE_3_TRAJECTORIES
    n_fractions = len(FIGURE_3_FRACTIONS)
    figure, axes = _figure(len(keys), n_fractions + 3)
    colors = PRIMITIVE_PURPLE_YELLOW
    for row, key in enumerate(keys):
        _prediction_row(axes[row, :n_fractions], library, key, trajectories[key],
                        {m: runs[m][key] for m in METHODS}, METHODS, FIGURE_3_FRACTIONS, colors,
                        row == 0, row == len(keys) - 1)

        run = runs["library"][key]
        phase = np.array([p.observed_phase for p in run.predictions])
        scale = np.array([p.scale[:, 0] for p in run.predictions])            # (T, N)
        shift = np.array([p.shift[:, 0] for p in run.predictions])
        contributions = np.array([p.contributions for p in run.predictions])
        coefficients, shares = axes[row, n_fractions], axes[row, n_fractions + 1]
        for n, color in enumerate(colors):
            coefficients.plot(phase, scale[:, n], color=color, linewidth=1.6)
            coefficients.plot(phase, shift[:, n], color=color, linewidth=1.6, linestyle="--")
            shares.plot(phase, contributions[:, n], color=color, linewidth=1.6)
        coefficients.axhline(1.0, color="0.7", linewidth=0.6)
        coefficients.axhline(0.0, color="0.7", linewidth=0.6)
        shares.set_ylim(-0.05, 1.05)
        for ax in (coefficients, shares):
            ax.set_xlim(0.0, 1.0)
            ax.grid(True, alpha=0.3)
        _error_panel(axes[row, -1], runs, METHODS, key)
        if row == 0:
            coefficients.set_title("scale u_n (solid), shift v_n (dashed)")
            shares.set_title("contribution d_n")
            axes[row, -1].set_title("prediction error")
        if row == len(keys) - 1:
            coefficients.set_xlabel("phase z")
            shares.set_xlabel("phase z")
    _legend(figure, [
        (_patch(COLORS["library"]), METHOD_LABELS["library"]),
        (_patch(COLORS["baseline"]), METHOD_LABELS["baseline"]),
        (_patch(colors[0]), library.names[0]),
        (_patch(colors[1]), library.names[1]),
        *_common_legend_entries(),
    ])
    figure.suptitle("Fig. 3 reconstruction: Tr5-Tr8, the library method's coefficients over time")
    save_figure_atomically(figure, path, dpi=100)


def figure_4(path, library, trajectories, runs):
    """Fig. 4: online RLS target weights (Eq. 5) against ridge regression (Eq. 1) on the data so far.

    The prediction shown is the library method's with its online weights; the
    ridge weights are fitted to the samples observed up to each column's t_k.
    """
    keys = FIGURE_4_TRAJECTORIES
    figure, axes = _figure(len(keys), len(FIGURE_4_FRACTIONS) + 1, height_per_row=2.8)
    basis = library.basis
    for row, key in enumerate(keys):
        values = trajectories[key]
        run = runs["library"][key]
        phase = np.linspace(0.0, 1.0, len(values))
        _prediction_row(axes[row, :-1], library, key, values, {"library": run}, ("library",), FIGURE_4_FRACTIONS,
                        PRIMITIVE_GREEN, row == 0, row == len(keys) - 1)
        for ax, fraction in zip(axes[row, :-1], FIGURE_4_FRACTIONS):
            index = observed_index(len(values), fraction)
            seen = basis.centers <= phase[index]
            online = run.target_weights[index][0]
            ridge = fit_weights(basis, phase[:index + 1], values[:index + 1, None])[0]
            ax.plot(basis.centers[seen], online[seen], linestyle="none", marker="*", markersize=7,
                    color=COLORS["library"])
            ax.plot(basis.centers[seen], ridge[seen], linestyle="none", marker="*", markersize=7,
                    color=COLORS["ridge"], markerfacecolor="none")
        _error_panel(axes[row, -1], runs, ("library",), key)
        if row == 0:
            axes[row, -1].set_title("library method's error")
    _legend(figure, [
        (_patch(COLORS["library"]), METHOD_LABELS["library"]),
        (_line(COLORS["library"], linestyle="none", marker="*", markersize=8), "online RLS weights (Eq. 5)"),
        (_line(COLORS["ridge"], linestyle="none", marker="*", markersize=8, markerfacecolor="none"),
         f"ridge-regression weights (Eq. 1, gamma = {DEFAULT_RIDGE:g}) on data so far"),
        (_patch("tab:green"), "library primitives"),
        *_common_legend_entries(),
    ], n_cols=4)
    figure.suptitle("Fig. 4 reconstruction: target weights at the centers c_m <= t_k, online vs ridge regression")
    save_figure_atomically(figure, path, dpi=100)


#: Line style of each variant in the reliability figure.
VARIANT_STYLES = {"calibrated": "-", "raw": "--"}


def reliability_figure(path, groups: Mapping, title: str) -> None:
    """Nominal against observed coverage of the band, per group of trajectories: both methods, raw and calibrated.

    Parameters
    ----------
    path : path
        PNG to write.
    groups : mapping of str to mapping of method to list of scores
        Per group (a panel), per method, the scores of each trajectory
        (:func:`~.core.evaluation.score_predictions`); every fraction of every
        trajectory counts the same.
    title : str
    """
    figure, axes = _figure(1, len(groups), width_per_col=4.0, height_per_row=3.8)
    levels = np.array(RELIABILITY_LEVELS)
    for ax, (label, methods) in zip(axes[0], groups.items()):
        ax.plot([0, 1], [0, 1], color="0.6", linewidth=0.8)
        for method, per_trajectory in methods.items():
            for variant, style in VARIANT_STYLES.items():
                observed = [score_variants(scores).get(variant) for scores in per_trajectory]
                if any(o is None for o in observed):
                    continue
                curve = np.mean([np.mean(o["reliability"], axis=0) for o in observed], axis=0)
                ax.plot(levels, curve, style, color=COLORS[method], marker="o", markersize=3,
                        label=f"{METHOD_LABELS[method]}, {variant}")
        ax.set_xlim(0.0, 1.0)
        ax.set_ylim(0.0, 1.0)
        ax.set_aspect("equal")
        ax.grid(True, alpha=0.3)
        ax.set_title(f"{label} ({len(next(iter(methods.values())))})")
        ax.set_xlabel("nominal coverage of the band")
    axes[0, 0].set_ylabel("observed coverage of the remainder")
    axes[0, 0].legend(fontsize=7, loc="upper left")
    figure.suptitle(title, fontsize=10)
    save_figure_atomically(figure, path, dpi=100)


def fit_convergence_figure(path, convergences: Mapping) -> None:
    """The fitted u_n and v_n after every sample against the truth (dashed), one row per library.

    Parameters
    ----------
    path : path
        PNG to write.
    convergences : mapping of str to dict
        Per library, :func:`.synthetic.fit_convergence` (u and v averaged over the DoFs).
    """
    import matplotlib

    figure, axes = _figure(len(convergences), 2, width_per_col=4.5, height_per_row=2.8)
    colors = matplotlib.colormaps["tab10"].colors
    for row, (name, convergence) in zip(axes, convergences.items()):
        phase = convergence["phase"]
        for case, color in zip(convergence["cases"], colors):
            label = f"{case['scale']:g} x + {case['shift_of_range']:g} range"
            for ax, key, truth in ((row[0], "u", case["scale"]), (row[1], "v_of_range", case["shift_of_range"])):
                ax.plot(phase, np.mean(case[key], axis=1), color=color, linewidth=1.3, label=label)
                ax.axhline(truth, color=color, linestyle="--", linewidth=0.8)
        row[0].set_ylabel(f"{name}\nfitted u_n")
        row[1].set_ylabel("fitted v_n / range")
        for ax in row:
            ax.axvline(0.5, color="0.6", linewidth=0.8)
            ax.grid(True, alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("observed phase")
    axes[0, 0].legend(fontsize=7, loc="best")
    figure.suptitle("Eq. 8 fit of the generating primitive on its mean scaled and shifted (dashed: the truth)",
                    fontsize=10)
    save_figure_atomically(figure, path, dpi=100)


# --------------------------------------------------------------------------- CLI
def cmd_experiments(args) -> int:
    """``promp-predictor experiments``: see :func:`run_experiments`."""
    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, got {args.seed}")
    params = load_params_file(args.params, predictor_only=True) if args.params else {}
    report = run_experiments(args.out, seed=args.seed, params=params)
    print(error_table_text(report["errors"], report["fractions"]))
    print(f"wrote figure2.png, figure3.png, figure4.png, calibration.png, table1.md, table1.json, errors.json "
          f"to {args.out}")
    return 0


def register(subparsers) -> None:
    """Add the ``experiments`` subcommand."""
    parser = subparsers.add_parser(
        "experiments", help="the paper's Sec. IV on rebuilt Tr1-Tr8: figures, Table I, errors",
        description="Run the library method and the baseline on a reconstruction of the paper's two 1-D "
                    "primitives and Tr1-Tr8; write Figs. 2-4 (PNG), Table I (Markdown, JSON), errors.json with "
                    "the errors and the band's calibration (raw and calibrated), and calibration.png.")
    parser.add_argument("--out", required=True, help="folder for the figures and tables (created if missing)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the demonstrations and Tr1 (default 0)")
    parser.add_argument("--params", help="YAML mapping of predictor parameters (each method takes the ones it has)")
    parser.set_defaults(func=cmd_experiments)
