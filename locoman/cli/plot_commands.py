"""`locoman plot`: learning curves of training runs, as the paper's Fig. 6 and 8.

The curve is the evaluation episode gain (the mean return of the deterministic evaluations, the
`eval` records of RUN_DIR/metrics.jsonl) against learner steps, and the evaluations' success rate
on a second panel. numpy and matplotlib are imported inside the functions, so other commands start
without them.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import click

if TYPE_CHECKING:
    import numpy as np


class RunError(ValueError):
    """A run directory (or an argument naming one) that cannot be plotted."""


@dataclass
class Curve:
    """One run group on a common grid of learner steps: mean and std over its runs."""

    label: str
    runs: int
    steps: np.ndarray
    return_mean: np.ndarray
    return_std: np.ndarray
    success_mean: np.ndarray | None  # fractions in [0, 1]; None: the task reports no success
    success_std: np.ndarray | None


@dataclass
class Baseline:
    """A horizontal reference, e.g. the default FSM (the zero action, the paper's method 4)."""

    label: str
    mean_return: float
    success_rate: float | None = None  # fraction in [0, 1]


def parse_run_groups(arguments: list[str]) -> dict[str, list[Path]]:
    """`[LABEL=]DIR` arguments -> {label: run directories}, in the order the labels first appear.

    Runs with the same label form one group; the runs given without a label form one group named
    after their directories. An argument that is an existing path is a directory even if it holds '='.
    """
    labelled: dict[str, list[Path]] = {}
    unlabelled: list[Path] = []
    for argument in arguments:
        label, separator, directory = argument.partition("=")
        if not separator or Path(argument).exists():
            unlabelled.append(Path(argument))
            continue
        if not label.strip() or not directory:
            raise RunError(f"{argument!r}: write a run as DIR or LABEL=DIR")
        labelled.setdefault(label.strip(), []).append(Path(directory))
    groups = {}
    if unlabelled:
        groups[", ".join(path.name or str(path) for path in unlabelled)] = unlabelled
    return groups | labelled


def parse_baseline(text: str) -> Baseline:
    """'LABEL=RETURN' or 'LABEL=RETURN,SUCCESS%', e.g. 'default FSM=11.9,52%'."""
    label, separator, values = text.rpartition("=")
    mean_return, _, success = values.partition(",")
    try:
        if not separator or not label.strip():
            raise ValueError
        baseline = Baseline(label.strip(), float(mean_return))
        if success:
            if not success.strip().endswith("%"):
                raise ValueError
            baseline.success_rate = float(success.strip()[:-1]) / 100
    except ValueError:
        raise RunError(
            f"--baseline {text!r}: write LABEL=RETURN or LABEL=RETURN,SUCCESS% (e.g. 'default FSM=11.9,52%')"
        ) from None
    return baseline


def eval_records(run_dir: Path) -> list[dict]:
    """The run's `eval` records, sorted by learner step (the last one of a repeated step wins)."""
    from locoman.rl.metrics import read_metrics

    if not Path(run_dir).is_dir():
        raise RunError(f"{run_dir}: no such run directory")
    by_step = {
        r["learner_step"]: r
        for r in read_metrics(run_dir)
        if r.get("kind") == "eval" and isinstance(r.get("mean_return"), (int, float))
    }
    if not by_step:
        raise RunError(f"{run_dir}: no evaluation records (kind 'eval') in metrics.jsonl")
    return [by_step[step] for step in sorted(by_step)]


def group_curve(label: str, run_dirs: list[Path]) -> Curve:
    """The mean ± std over the runs of a group.

    Runs evaluate at different learner steps (eval_period, resumes), so each run's curve is linearly
    interpolated onto the union of the group's evaluation steps within the range every run covers
    (no extrapolation). A single run is drawn as recorded, with no band.
    """
    import numpy as np

    runs = [eval_records(run_dir) for run_dir in run_dirs]
    first = max(records[0]["learner_step"] for records in runs)
    last = min(records[-1]["learner_step"] for records in runs)
    if first > last:
        raise RunError(
            f"group {label!r}: its runs' evaluations share no range of learner steps (one ends before another starts)"
        )
    steps = np.unique([r["learner_step"] for records in runs for r in records])
    steps = steps[(steps >= first) & (steps <= last)].astype(float)

    def aligned(records: list[dict], key: str) -> np.ndarray:
        points = [(r["learner_step"], r[key]) for r in records if isinstance(r.get(key), (int, float))]
        x, y = zip(*points)
        return np.interp(steps, x, y)

    returns = np.stack([aligned(records, "mean_return") for records in runs])
    has_success = all(any(isinstance(r.get("success_rate"), (int, float)) for r in records) for records in runs)
    success = np.stack([aligned(records, "success_rate") for records in runs]) if has_success else None
    return Curve(
        label,
        len(runs),
        steps,
        returns.mean(0),
        returns.std(0),
        None if success is None else success.mean(0),
        None if success is None else success.std(0),
    )


def draw(
    curves: list[Curve],
    out: Path,
    baselines: Sequence[Baseline] = (),
    title: str | None = None,
    size: tuple[float, float] = (6.4, 6.0),
    dpi: int = 150,
) -> None:
    """Write the figure to `out` (format from its suffix): episode gain above, success rate below.

    The success panel is left out when no curve has a success rate. Raises OSError when `out`
    cannot be written.
    """
    from matplotlib.figure import Figure  # the object API with the Agg canvas: no display, no pyplot

    with_success = any(curve.success_mean is not None for curve in curves)
    figure = Figure(figsize=size, dpi=dpi, layout="constrained")
    axes = figure.subplots(2 if with_success else 1, 1, sharex=True, squeeze=False)[:, 0]
    gain = axes[0]
    colours = [f"C{i % 10}" for i in range(len(curves))]
    for curve, colour in zip(curves, colours):
        name = f"{curve.label} ({curve.runs} runs)" if curve.runs > 1 else curve.label
        gain.plot(curve.steps, curve.return_mean, color=colour, label=name)
        gain.fill_between(
            curve.steps,
            curve.return_mean - curve.return_std,
            curve.return_mean + curve.return_std,
            color=colour,
            alpha=0.25,
            linewidth=0,
        )
        if curve.success_mean is not None:
            axes[1].plot(curve.steps, 100 * curve.success_mean, color=colour)
            axes[1].fill_between(
                curve.steps,
                100 * (curve.success_mean - curve.success_std),
                100 * (curve.success_mean + curve.success_std),
                color=colour,
                alpha=0.25,
                linewidth=0,
            )
    for index, baseline in enumerate(baselines):
        style = {"color": "0.3", "linestyle": ("--", ":", "-.")[index % 3], "linewidth": 1.2}
        gain.axhline(baseline.mean_return, label=baseline.label, **style)
        if with_success and baseline.success_rate is not None:
            axes[1].axhline(100 * baseline.success_rate, **style)
    gain.set_ylabel("episode gain\n(mean evaluation return)")
    gain.legend(loc="best", fontsize="small")
    if with_success:
        axes[1].set_ylabel("success rate [%]")
        axes[1].set_ylim(-5, 105)
    axes[-1].set_xlabel("learner steps")
    for ax in axes:
        ax.grid(alpha=0.3)
    if title:
        gain.set_title(title)
    figure.savefig(out)


def _fail(message: str, code: int) -> None:
    click.echo(f"error: {message}", err=True)
    sys.exit(code)


def _size(text: str) -> tuple[float, float]:
    width, separator, height = text.lower().partition("x")
    try:
        size = float(width), float(height)
    except ValueError:
        size = (0.0, 0.0)
    if not separator or min(size) <= 0:
        raise click.BadParameter(f"{text!r}: write WIDTHxHEIGHT in inches, e.g. 6.4x6")
    return size


@click.command()
@click.argument("runs", nargs=-1, required=True, metavar="[LABEL=]RUN_DIR...")
@click.option(
    "-o",
    "--out",
    required=True,
    type=click.Path(dir_okay=False, path_type=Path),
    help="The figure: .png, .svg or .pdf.",
)
@click.option(
    "--baseline",
    "baselines",
    multiple=True,
    metavar="LABEL=RETURN[,SUCCESS%]",
    help="A horizontal reference line, e.g. 'default FSM=11.9,52%' (repeatable).",
)
@click.option("--title", help="A title above the figure.")
@click.option("--size", default="6.4x6", show_default=True, help="Figure size WIDTHxHEIGHT in inches.")
@click.option(
    "--dpi",
    default=150,
    show_default=True,
    type=click.IntRange(min=10, max=1200),
    help="Pixels per inch (PNG size = size × dpi).",
)
def plot(runs: tuple[str, ...], out: Path, baselines: tuple[str, ...], title: str | None, size: str, dpi: int) -> None:
    """Draw the learning curves of training runs (the paper's Fig. 6/8).

    Top: the evaluation episode gain (mean return of the deterministic evaluations) against learner
    steps, mean ± std shaded over the runs of a group. Below: their success rate.

    Each run is RUN_DIR or LABEL=RUN_DIR; runs with the same label are one group (one curve), the
    runs without a label form one group. For example, two methods against the default FSM:

    \b
        locoman plot fsm=runs/box-1 fsm=runs/box-2 uniform=runs/box-u \\
            -o curve.png --baseline "default FSM=11.9,52%"
    """
    suffix = out.suffix.lower()
    if suffix not in (".png", ".svg", ".pdf"):
        raise click.UsageError(f"-o {out.name!r}: use a .png, .svg or .pdf file")
    figure_size = _size(size)
    try:
        groups = parse_run_groups(list(runs))
        references = [parse_baseline(text) for text in baselines]
        curves = [group_curve(label, run_dirs) for label, run_dirs in groups.items()]
    except RunError as error:
        _fail(str(error), 2)
    try:
        draw(curves, out, references, title=title, size=figure_size, dpi=dpi)
    except OSError as error:
        _fail(f"cannot write {out}: {error.strerror or error}", 1)
    click.echo(f"{out}: {len(curves)} curve(s) from {sum(c.runs for c in curves)} run(s)")


COMMANDS = [plot]
