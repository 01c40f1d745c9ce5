"""A campaign's summary and plots, drawn from its stored rows alone (so a report can be redrawn without flying).

Plots (PNG, matplotlib Agg): a survival map per pair of swept axes (survival rate as a heat map over the two axes,
each cell with its count; sampled ranges binned), outcome counts, the detection-latency histogram and the
deviation histogram.
"""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path

import numpy as np

from fcsim.campaign.axes import AXIS, ValueKind
from fcsim.campaign.spec import Range, Spec

BINS = 8  # a sampled range is shown in this many equal bins
HISTOGRAM_BINS = 30  # of the latency and deviation histograms
NAN = float("nan")


# --- grouping rows by an axis ----------------------------------------------------------------------------------


def groups(spec: Spec, axis: str, rows: list[dict]) -> tuple[list[str], list[int]]:
    """(labels, the group index of each row) of a swept axis: its distinct listed values in spec order, or BINS bins
    of its range ("a..b")."""
    values = spec.axes[axis]
    if isinstance(values, Range):
        edges = np.linspace(values.low, values.high, BINS + 1)
        labels = [f"{_short(edges[i])}..{_short(edges[i + 1])}" for i in range(BINS)]
        index = [min(int(np.searchsorted(edges, float(r[axis]), side="right")) - 1, BINS - 1) for r in rows]
        return labels, [max(i, 0) for i in index]
    distinct = list(dict.fromkeys(values))  # a value listed more than once (a weight when sampled) is one group
    position = {v: i for i, v in enumerate(distinct)}
    return [_label(v) for v in distinct], [position.get(r[axis], 0) for r in rows]


def _short(x: float) -> str:
    return f"{x:.3g}"


def _label(value: object) -> str:
    return _short(value) if isinstance(value, float) else str(value)


def _rate(survived: int, cases: int) -> float | None:
    return survived / cases if cases else None


# --- the summary -----------------------------------------------------------------------------------------------


def summarise(spec: Spec, rows: list[dict], *, wall_s: float, flown: int, backend: str) -> dict:
    """summary.json: totals, outcome counts, survival per swept axis, detection and deviation figures, throughput.
    JSON-ready (no NaN: None where a figure does not exist)."""
    from fcsim import __version__

    survived = sum(bool(r["survived"]) for r in rows)
    per_axis = {}
    for axis in spec.swept:
        labels, index = groups(spec, axis, rows)
        cases, alive = np.zeros(len(labels), int), np.zeros(len(labels), int)
        for r, i in zip(rows, index, strict=True):
            cases[i] += 1
            alive[i] += bool(r["survived"])
        per_axis[axis] = [{"value": label, "cases": int(n), "survived": int(k), "survival_rate": _rate(int(k), int(n))}
                          for label, n, k in zip(labels, cases, alive, strict=True)]
    latency = [r["detect_latency_s"] for r in rows if _finite(r.get("detect_latency_s"))]
    deviation = [r["max_deviation_m"] for r in rows if _finite(r.get("max_deviation_m"))]
    return {
        "campaign": spec.name,
        "scenario": spec.scenario,
        "cases": len(rows),
        "survived": survived,
        "survival_rate": _rate(survived, len(rows)),
        "outcomes": dict(sorted(Counter(r["outcome"] for r in rows).items())),
        "per_axis": per_axis,
        "false_alarms": int(sum(int(r.get("false_alarms") or 0) for r in rows)),
        "detect_latency_s": _stats(latency),
        "max_deviation_m": _stats(deviation),
        "flown": flown,
        "wall_s": round(float(wall_s), 3),
        "cases_per_minute": round(60.0 * flown / wall_s, 1) if wall_s > 0 and flown else None,
        "backend": backend,
        "fcsim_version": __version__,
    }


def _finite(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _stats(values: list[float]) -> dict | None:
    if not values:
        return None
    a = np.asarray(values, dtype=float)
    return {"cases": int(a.size), "median": float(np.median(a)), "p95": float(np.percentile(a, 95)),
            "max": float(a.max())}


# --- plots -----------------------------------------------------------------------------------------------------


def draw_report(spec: Spec, rows: list[dict], out: Path) -> list[Path]:
    """Every plot of the campaign into `out`; returns the files written."""
    written = [_survival_map(spec, rows, x, y, out) for x, y in spec.maps]
    if len(spec.swept) == 1:
        written.append(_survival_bars(spec, rows, spec.swept[0], out))
    written.append(_outcomes(spec, rows, out))
    written.append(_histogram(rows, "detect_latency_s", 1e3, "detection latency (ms)", out / "detect_latency.png",
                              spec, "no failure was detected (announced, nominal, or never found)"))
    written.append(_histogram(rows, "max_deviation_m", 1.0, "largest distance from the hold point (m)",
                              out / "deviation.png", spec, "no case reached its failure"))
    return written


def _figure(width: float = 7.0, height: float = 5.0):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=110)
    FigureCanvasAgg(fig)
    return fig


def _axis_title(name: str) -> str:
    axis = AXIS[name]
    return f"{name} ({axis.unit})" if axis.unit else name


def _survival_map(spec: Spec, rows: list[dict], x: str, y: str, out: Path) -> Path:
    xl, xi = groups(spec, x, rows)
    yl, yi = groups(spec, y, rows)
    cases, alive = np.zeros((len(yl), len(xl))), np.zeros((len(yl), len(xl)))
    for r, i, j in zip(rows, xi, yi, strict=True):
        cases[j, i] += 1
        alive[j, i] += bool(r["survived"])
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = np.where(cases > 0, alive / cases, np.nan)
    fig = _figure(max(5.0, 1.0 + 0.9 * len(xl)), max(3.5, 1.5 + 0.6 * len(yl)))
    ax = fig.add_subplot()
    image = ax.imshow(np.ma.masked_invalid(rate), origin="lower", cmap="RdYlGn", vmin=0.0, vmax=1.0, aspect="auto")
    for j in range(len(yl)):
        for i in range(len(xl)):
            if cases[j, i]:
                ax.text(i, j, f"{100 * rate[j, i]:.0f} %\n({int(cases[j, i])})", ha="center", va="center",
                        fontsize=7)
    ax.set_xticks(range(len(xl)), xl, rotation=30 if AXIS[x].kind is not ValueKind.TEXT else 0, fontsize=8)
    ax.set_yticks(range(len(yl)), yl, fontsize=8)
    ax.set_xlabel(_axis_title(x))
    ax.set_ylabel(_axis_title(y))
    ax.set_title(f"{spec.name}: survival over {x} and {y} ({len(rows)} cases)", fontsize=10)
    fig.colorbar(image, ax=ax, label="survival rate")
    fig.tight_layout()
    path = out / f"survival_{x}_{y}.png"
    fig.savefig(path)
    return path


def _survival_bars(spec: Spec, rows: list[dict], axis: str, out: Path) -> Path:
    labels, index = groups(spec, axis, rows)
    cases, alive = np.zeros(len(labels)), np.zeros(len(labels))
    for r, i in zip(rows, index, strict=True):
        cases[i] += 1
        alive[i] += bool(r["survived"])
    fig = _figure()
    ax = fig.add_subplot()
    with np.errstate(invalid="ignore", divide="ignore"):
        ax.bar(range(len(labels)), np.where(cases > 0, alive / cases, 0.0), color="C2")
    ax.set_xticks(range(len(labels)), labels, rotation=30, fontsize=8)
    ax.set_ylim(0, 1.05)
    ax.set_xlabel(_axis_title(axis))
    ax.set_ylabel("survival rate")
    ax.set_title(f"{spec.name}: survival over {axis} ({len(rows)} cases)", fontsize=10)
    fig.tight_layout()
    path = out / f"survival_{axis}.png"
    fig.savefig(path)
    return path


def _outcomes(spec: Spec, rows: list[dict], out: Path) -> Path:
    counts = Counter(("survived" if r["survived"] else f"{r['outcome']} (not survived)") for r in rows)
    names = sorted(counts, key=lambda n: (n != "survived", n))
    fig = _figure(7.0, 3.5)
    ax = fig.add_subplot()
    bars = ax.barh(range(len(names)), [counts[n] for n in names],
                   color=["C2" if n == "survived" else "C3" for n in names])
    ax.bar_label(bars, fontsize=8)
    ax.set_yticks(range(len(names)), names, fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel("cases")
    ax.set_title(f"{spec.name}: outcomes of {len(rows)} cases", fontsize=10)
    fig.tight_layout()
    path = out / "outcomes.png"
    fig.savefig(path)
    return path


def _bin_edges(values: list[float], count: int = HISTOGRAM_BINS) -> np.ndarray:
    """`count` equal bins over the values' range, or one bin around them where they (all but) coincide (the same
    deviation to the last bits in two cases: numpy cannot cut a span of 1e-16 into 30 bins)."""
    low, high = min(values), max(values)
    if high - low <= 1e-9 * max(1.0, abs(low), abs(high)):
        half = max(0.05 * abs(low), 1e-3)
        return np.array([low - half, high + half])
    return np.linspace(low, high, count + 1)


def _histogram(rows: list[dict], column: str, scale: float, label: str, path: Path, spec: Spec,
               empty: str) -> Path:
    fig = _figure(7.0, 3.5)
    ax = fig.add_subplot()
    survived = [scale * r[column] for r in rows if r["survived"] and _finite(r.get(column))]
    lost = [scale * r[column] for r in rows if not r["survived"] and _finite(r.get(column))]
    if survived or lost:
        ax.hist([survived, lost], bins=_bin_edges(survived + lost), stacked=True, color=["C2", "C3"],
                label=[f"survived ({len(survived)})", f"not survived ({len(lost)})"])
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, empty, transform=ax.transAxes, ha="center", va="center")
    ax.set_xlabel(label)
    ax.set_ylabel("cases")
    ax.set_title(f"{spec.name}: {label}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    return path
