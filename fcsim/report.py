"""Plots like the paper's Figs 4-9 (PNG, matplotlib Agg) and a run's output files.

`results` everywhere is a list of run results: objects with .scenario, .controller, .vehicle and .log
(a FlightLog); .seed, .outcome (an Enum whose value is a sentence) and .wall_time_s are used when present
(fcsim.runner.RunResult has them all).

Figures are drawn on matplotlib.figure.Figure objects with the Agg canvas, never through pyplot, so no GUI
backend or global figure state is involved.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from fcsim import metrics
from fcsim.flightlog import FlightLog

if TYPE_CHECKING:  # matplotlib is imported when a figure is drawn (0.4 s: a run without plots does not pay it)
    from matplotlib.figure import Figure

_CONTROLLER_COLORS = {"lqi": "C0", "mpc": "C1"}
_ROTOR_COLORS = ("C0", "C1", "C2", "C3")
_MAX_EVENT_LINES = 24


# --- helpers -------------------------------------------------------------------------------------------


def controller_label(controller: str) -> str:
    """Display name of a controller: "lqi" -> "LQI"."""
    return controller.upper() if len(controller) <= 4 else controller


def _run_label(run: Any, several_vehicles: bool) -> str:
    label = controller_label(run.controller)
    return f"{label} ({run.vehicle})" if several_vehicles else label


def _run_color(run: Any, index: int) -> str:
    return _CONTROLLER_COLORS.get(run.controller, f"C{(index + 2) % 10}")


def _title(results: Sequence[Any], what: str) -> str:
    scenarios = ", ".join(dict.fromkeys(r.scenario for r in results))
    vehicles = ", ".join(dict.fromkeys(r.vehicle for r in results))
    return f"{scenarios} on {vehicles}: {what}"


def _several_vehicles(results: Sequence[Any]) -> bool:
    return len({r.vehicle for r in results}) > 1


def _events(results: Sequence[Any]) -> list[tuple[float, str]]:
    """Events of all runs in time order. An event every run has (same text, same time to 10 ms) appears
    once; one only some runs have is prefixed with their labels, e.g. "[LQI] mode: holding position"."""
    several = _several_vehicles(results)
    owners: dict[tuple[float, str], list[str]] = {}
    for run in results:
        for event in getattr(run.log, "events", []):
            key = (round(float(event.time_s), 2), str(event.text))
            label = _run_label(run, several)
            if label not in owners.setdefault(key, []):
                owners[key].append(label)
    everyone = len({_run_label(r, several) for r in results})
    out = []
    for (t, text), labels in sorted(owners.items()):
        out.append((t, text if len(labels) == everyone else f"[{', '.join(labels)}] {text}"))
    return out


def _event_clusters(events: list[tuple[float, str]], span_s: float) -> list[tuple[float, str]]:
    """(time, marker text) per group of events closer than 1 % of the time span: "3" or "4-6"."""
    clusters: list[tuple[float, int, int]] = []  # (time, first number, last number)
    for i, (t, _) in enumerate(events, start=1):
        if clusters and t - clusters[-1][0] <= 0.01 * span_s:
            clusters[-1] = (clusters[-1][0], clusters[-1][1], i)
        else:
            clusters.append((t, i, i))
    return [(t, str(a) if a == b else f"{a}-{b}") for t, a, b in clusters]


def _figure(
    results: Sequence[Any], nrows: int, height_in: float, width_in: float = 8.0
) -> tuple[Figure, Any]:
    """A figure with nrows stacked axes sharing time, and below them a numbered list of the runs' events
    (the axes carry thin vertical lines with the numbers). Returns (figure, axes array)."""
    events = _events(results)
    if not events:
        fig = _new_figure(figsize=(width_in, height_in), layout="constrained")
        return fig, np.atleast_1d(fig.subplots(nrows, 1, sharex=True))
    shown = events[:_MAX_EVENT_LINES]
    lines = [f"{i:>2}  {t:7.2f} s  {text}" for i, (t, text) in enumerate(shown, start=1)]
    if len(events) > len(shown):
        lines.append(f"    ... and {len(events) - len(shown)} more (see the log's .json sidecar)")
    columns = 2 if len(lines) > 6 else 1
    per_column = math.ceil(len(lines) / columns)
    list_height = 0.14 * per_column + 0.2
    fig = _new_figure(figsize=(width_in, height_in + list_height), layout="constrained")
    top, bottom = fig.subfigures(2, 1, height_ratios=[height_in, list_height])
    axes = np.atleast_1d(top.subplots(nrows, 1, sharex=True))
    width = 130 if columns == 1 else 66
    for c in range(columns):
        chunk = [line if len(line) <= width else line[: width - 1] + "…"
                 for line in lines[c * per_column : (c + 1) * per_column]]
        bottom.text(0.01 + 0.5 * c, 0.98, "\n".join(chunk), transform=bottom.transSubfigure, va="top",
                    ha="left", family="monospace", fontsize=6.5, color="0.25")
    t_all = np.concatenate([r.log["t"] for r in results if len(r.log)]) if results else np.zeros(1)
    span = float(t_all.max() - t_all.min()) if t_all.size else 1.0
    for ax in axes:
        for t, _ in events:
            ax.axvline(t, color="0.45", lw=0.6, ls=":", zorder=0)
    for t, marker in _event_clusters(shown, span or 1.0):
        axes[0].annotate(marker, xy=(t, 1.0), xycoords=("data", "axes fraction"), xytext=(1.5, -1.5),
                         textcoords="offset points", fontsize=6, va="top", ha="left", color="0.25")
    return fig, axes


def _new_figure(**options: Any) -> Figure:
    from matplotlib.figure import Figure

    return Figure(**options)


def _save(fig: Figure, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=120)
    return path


def _thrust_limits(vehicle: str) -> tuple[float, float] | None:
    """(min, max) running-rotor thrust of a vehicle preset (N), None if unknown."""
    from firmware_py.airframe import AirframeError, load_airframe

    try:
        airframe = load_airframe(vehicle)
    except AirframeError:
        return None
    return airframe.thrust_min_n, airframe.thrust_max_n


def failed_rotors(log: FlightLog) -> tuple[int, ...]:
    """Rotors (numbered 1..4) whose propeller effectiveness is 0 at the end of the log."""
    if len(log) == 0:
        return ()
    last = log.columns("lam1", "lam2", "lam3", "lam4")[-1]
    return tuple(i + 1 for i in range(4) if last[i] <= 0.0)


def equilibrium_for(vehicle: str, failed: Sequence[int], rho: float = 0.5) -> Any | None:
    """The relaxed-hover equilibrium (firmware_py.control.hover.RelaxedHover) for a vehicle preset and its
    lost rotors (numbered 1..4); None when there is none (no failure, adjacent pair) or no solver."""
    if not failed:
        return None
    try:
        from firmware_py.airframe import load_airframe
        from firmware_py.control.hover import cached_relaxed_hover

        return cached_relaxed_hover(load_airframe(vehicle), failed, rho=rho)
    except (ImportError, ValueError, ArithmeticError, RuntimeError):
        return None


def _hover_per_run(results: Sequence[Any], hover: Any) -> list[Any | None]:
    """hover may be None, one equilibrium for all runs, a sequence aligned with results, or a mapping
    vehicle -> equilibrium."""
    if hover is None:
        return [None] * len(results)
    if isinstance(hover, Mapping):
        return [hover.get(r.vehicle) for r in results]
    if isinstance(hover, Sequence) and not isinstance(hover, str | bytes):
        if len(hover) != len(results):
            raise ValueError(f"{len(hover)} equilibria given for {len(results)} runs")
        return list(hover)
    return [hover] * len(results)


# --- figures ------------------------------------------------------------------------------------------


def plot_position_error(results: Sequence[Any], path: Path) -> Path:
    """Paper Figs 4/7: |p_ref - p| in x, y, z (m) against time, runs overlaid, one axis per coordinate."""
    fig, axes = _figure(results, 3, 7.0)
    several = _several_vehicles(results)
    for i, run in enumerate(results):
        log = run.log
        for ax, (pos, ref) in zip(axes, zip(metrics.POSITION, metrics.REFERENCE, strict=True), strict=True):
            ax.plot(log["t"], np.abs(log[ref] - log[pos]), color=_run_color(run, i), lw=1.1,
                    label=_run_label(run, several))
    for ax, name in zip(axes, "xyz", strict=True):
        ax.set_ylabel(f"|{name}_ref - {name}| (m)")
        ax.grid(True, alpha=0.4)
    axes[-1].set_xlabel("time (s)")
    if results:
        axes[0].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    fig.suptitle(_title(results, "position error"))
    return _save(fig, path)


def plot_rotor_thrusts(
    results: Sequence[Any], path: Path, limits: tuple[float, float] | None = None
) -> Path:
    """Paper Figs 5/8: thrust of each rotor F1..F4 (N) against time, one panel per run, with the running
    rotor's thrust limits dashed (from `limits`, N, or else the run's vehicle preset)."""
    n = max(1, len(results))
    fig, axes = _figure(results, n, 2.6 * n + 0.6)
    several = _several_vehicles(results)
    for ax, run in zip(axes, results, strict=False):
        log = run.log
        for k in range(4):
            ax.plot(log["t"], log[f"F{k + 1}"], color=_ROTOR_COLORS[k], lw=1.0, label=f"F{k + 1}")
        bounds = limits if limits is not None else _thrust_limits(run.vehicle)
        if bounds is not None:
            ax.axhline(bounds[0], color="k", lw=0.8, ls="--", label="thrust limits")
            ax.axhline(bounds[1], color="k", lw=0.8, ls="--")
        ax.set_ylabel("thrust (N)")
        ax.set_title(f"{_run_label(run, several)}: {run.scenario} on {run.vehicle}", fontsize=9)
        ax.grid(True, alpha=0.4)
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(_title(results, "rotor thrusts"))
    return _save(fig, path)


def plot_reduced_attitude(results: Sequence[Any], path: Path, hover: Any = None) -> Path:
    """Paper Figs 6/9: reduced-attitude errors while a failure configuration is active (config != 0):
    |n_x - nbar_x|, |n_y - nbar_y| and, given the equilibrium (`hover` with .omega_rad_s, rad/s),
    |p - pbar|, |q - qbar| (rad/s). Nominal-flight rows are masked. `hover`: see _hover_per_run."""
    hovers = _hover_per_run(results, hover)
    with_rates = any(h is not None for h in hovers)
    panels = [("n_x", "nbar_x", "|n_x - n̄_x|"), ("n_y", "nbar_y", "|n_y - n̄_y|")]
    if with_rates:
        panels += [("p", 0, "|p - p̄| (rad/s)"), ("q", 1, "|q - q̄| (rad/s)")]
    fig, axes = _figure(results, len(panels), 2.0 * len(panels) + 1.2)
    several = _several_vehicles(results)
    any_active = False
    for i, (run, eq) in enumerate(zip(results, hovers, strict=True)):
        log = run.log
        active = log["config"] != 0
        any_active = any_active or bool(active.any())
        for ax, (col, ref, _) in zip(axes, panels, strict=True):
            if isinstance(ref, str):
                err = np.abs(log[col] - log[ref])
            elif eq is not None:
                err = np.abs(log[col] - float(np.asarray(eq.omega_rad_s)[ref]))
            else:
                continue
            ax.plot(log["t"], np.where(active, err, np.nan), color=_run_color(run, i), lw=1.0,
                    label=_run_label(run, several))
    for ax, (_, _, label) in zip(axes, panels, strict=True):
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.4)
    axes[-1].set_xlabel("time (s)")
    if not any_active:
        axes[0].text(0.5, 0.5, "nominal configuration throughout", transform=axes[0].transAxes,
                     ha="center", va="center", color="0.4")
    elif results:
        axes[0].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    fig.suptitle(_title(results, "reduced attitude about the relaxed hover"))
    return _save(fig, path)


def plot_trajectory_3d(results: Sequence[Any], path: Path) -> Path:
    """3-D path of each run (m, world z up) with the reference path dashed."""
    from mpl_toolkits.mplot3d import Axes3D  # noqa: F401  (registers the 3d projection)

    fig = _new_figure(figsize=(7.0, 6.0), layout="constrained")
    ax = fig.add_subplot(projection="3d")
    several = _several_vehicles(results)
    for i, run in enumerate(results):
        log = run.log
        ax.plot(log["x"], log["y"], log["z"], color=_run_color(run, i), lw=1.0,
                label=_run_label(run, several))
    if results:
        ref = results[0].log
        ax.plot(ref["x_ref"], ref["y_ref"], ref["z_ref"], color="k", lw=0.8, ls="--", label="reference")
        ax.legend(loc="upper left", fontsize=8)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.set_title(_title(results, "trajectory"))
    return _save(fig, path)


# --- output files ----------------------------------------------------------------------------------------


def _json_value(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def run_record(run: Any, scores: metrics.Scores) -> dict:
    """A run's identity, outcome and scores as plain JSON-ready data; rotor_limits_ok checks the running
    rotors' commands against the vehicle preset's thrust limits (None for an unknown vehicle)."""
    outcome = getattr(run, "outcome", None)
    limits = _thrust_limits(run.vehicle)
    return {
        "scenario": run.scenario,
        "vehicle": run.vehicle,
        "controller": run.controller,
        "seed": getattr(run, "seed", None),
        "outcome": getattr(outcome, "name", None if outcome is None else str(outcome)),
        "outcome_text": getattr(outcome, "value", None),
        "wall_time_s": _json_value(getattr(run, "wall_time_s", None)),
        "rotor_limits_ok": None if limits is None else scores.rotor_limits_ok(*limits),
        "scores": scores.as_dict(),
    }


def write_run_outputs(
    results: Sequence[Any],
    out_dir: Path,
    *,
    plots: bool = True,
    hover: Any = "auto",
    scores: Sequence[metrics.Scores] | None = None,
    t_end: float | None = None,
) -> list[Path]:
    """Write each run's CSV log (<scenario>_<controller>.csv, with its .json sidecar), the figures
    (<scenario>_position_error.png, _rotor_thrusts.png, _reduced_attitude.png, _trajectory_3d.png: the runs
    of one scenario and vehicle overlaid) and <scenario>_scores.json. When the runs span several vehicles,
    the vehicle joins every name (<scenario>_<vehicle>_...). Returns the paths written.

    hover: "auto" solves each run's relaxed hover from its lost rotors (skipped if unavailable); None skips
    the rate panels; or as plot_reduced_attitude takes it. scores: precomputed, aligned with results; else
    computed by metrics.score over 0..t_end s (default 25 s).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    results = list(results)
    if scores is None:
        scores = [metrics.score(r.log, t_end=25.0 if t_end is None else t_end) for r in results]
    if len(scores) != len(results):
        raise ValueError(f"{len(scores)} scores given for {len(results)} runs")
    several = _several_vehicles(results)
    written: list[Path] = []

    groups: dict[tuple[str, str], list[int]] = {}
    for i, run in enumerate(results):
        groups.setdefault((run.scenario, run.vehicle), []).append(i)

    if isinstance(hover, str) and hover == "auto":
        cache: dict[tuple[str, tuple[int, ...]], Any] = {}
        hovers: list[Any] = []
        for run in results:
            key = (run.vehicle, failed_rotors(run.log))
            if key not in cache:
                cache[key] = equilibrium_for(*key)
            hovers.append(cache[key])
    else:
        hovers = _hover_per_run(results, hover)

    for (scenario, vehicle), members in groups.items():
        prefix = f"{scenario}_{vehicle}" if several else scenario
        runs = [results[i] for i in members]
        for run in runs:
            csv_path = out_dir / f"{prefix}_{run.controller}.csv"
            run.log.write_csv(csv_path)
            written += [csv_path, csv_path.with_suffix(".json")]
        if plots:
            written.append(plot_position_error(runs, out_dir / f"{prefix}_position_error.png"))
            written.append(plot_rotor_thrusts(runs, out_dir / f"{prefix}_rotor_thrusts.png"))
            written.append(plot_reduced_attitude(runs, out_dir / f"{prefix}_reduced_attitude.png",
                                                 hover=[hovers[i] for i in members]))
            written.append(plot_trajectory_3d(runs, out_dir / f"{prefix}_trajectory_3d.png"))
        record = {
            "scenario": scenario,
            "vehicle": vehicle,
            "runs": [run_record(results[i], scores[i]) for i in members],
        }
        scores_path = out_dir / f"{prefix}_scores.json"
        scores_path.write_text(json.dumps(record, indent=2) + "\n")
        written.append(scores_path)
    return written
