"""Plot a CSV written by gcs_scripts.record to PNG: position and attitude against vehicle time.

    python -m gcs_scripts.plot_flight flight.csv [--output flight.png]

Top: north, east (m) and height (= -down, m) about home, with the reference dashed when the CSV has
ref_north_m / ref_east_m / ref_down_m columns. Below: roll and pitch (deg), then yaw (deg) on its own axes (it
spins after a rotor loss). A vertical line marks each failure
STATUSTEXT (the `# STATUSTEXT` comment lines: severity CRITICAL or worse, or a text naming a failure; not
the ones saying it was cleared).
Prints the PNG's path. Exit codes: 0 written; 2 the CSV is missing, unreadable or has no rows.
"""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path

import numpy as np

from gcs_scripts.client import EXIT_OK, VehicleError, progress, run_main
from gcs_scripts.record import STATUSTEXT_TAG

FAILURE_WORDS = ("failure", "lost", "failed")
CRITICAL = 2  # MAV_SEVERITY_CRITICAL


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m gcs_scripts.plot_flight", description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("csv", type=Path, help="a CSV from gcs_scripts.record")
    parser.add_argument("--output", type=Path, default=None, help="PNG path (default: the CSV's with .png)")
    return parser


def read_flight(path: Path) -> tuple[dict[str, np.ndarray], list[tuple[float, int, str]]]:
    """(numeric columns by name, [(vehicle time s, severity, text)] of the STATUSTEXT lines)."""
    try:
        lines = path.read_text().splitlines()
    except OSError as exc:
        raise VehicleError(f"cannot read {path}: {exc}") from exc
    texts = []
    for line in lines:
        if line.startswith(STATUSTEXT_TAG):
            parts = line[len(STATUSTEXT_TAG):].strip().split(" ", 2)
            if len(parts) >= 2:
                texts.append((float(parts[0]), int(parts[1]), parts[2] if len(parts) > 2 else ""))
    rows = list(csv.reader(line for line in lines if line and not line.startswith("#")))
    if len(rows) < 2 or "time_s" not in rows[0]:
        raise VehicleError(f"{path} has no telemetry rows (a header with time_s and at least one row needed)")
    header, body = rows[0], rows[1:]
    columns: dict[str, np.ndarray] = {}
    for i, name in enumerate(header):
        try:
            columns[name] = np.array([float(r[i]) for r in body])
        except (ValueError, IndexError):
            continue  # text columns (mode)
    return columns, texts


def is_failure(severity: int, text: str) -> bool:
    """A STATUSTEXT announcing a failure (not one clearing it)."""
    low = text.lower()
    if "cleared" in low or "healthy" in low or "working again" in low:
        return False
    return severity <= CRITICAL or any(w in low for w in FAILURE_WORDS)


def plot(columns: dict[str, np.ndarray], texts: list[tuple[float, int, str]], output: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = columns["time_s"]
    fig, (ax_pos, ax_att, ax_yaw) = plt.subplots(3, 1, sharex=True, figsize=(10, 9),
                                                 gridspec_kw={"height_ratios": (2, 1, 1)})
    for name, label, sign in (("north_m", "north", 1.0), ("east_m", "east", 1.0), ("down_m", "height", -1.0)):
        (line,) = ax_pos.plot(t, sign * columns[name], label=f"{label} (m)")
        ref = "ref_" + name
        if ref in columns:
            ax_pos.plot(t, sign * columns[ref], "--", color=line.get_color(), label=f"{label} reference")
    for name in ("roll_rad", "pitch_rad"):
        ax_att.plot(t, np.degrees(columns[name]), label=name.removesuffix("_rad") + " (deg)")
    ax_yaw.plot(t, np.degrees(columns["yaw_rad"]), color="tab:green", label="yaw (deg; spins after a rotor loss)")
    marked = False
    for when, severity, text in texts:
        if is_failure(severity, text):
            for ax in (ax_pos, ax_att, ax_yaw):
                ax.axvline(when, color="red", linestyle=":", label=None if marked else "failure")
            ax_pos.annotate(text[:40], (when, ax_pos.get_ylim()[1]), rotation=90, va="top", fontsize=7, color="red")
            marked = True
    ax_pos.set_ylabel("position (m, about home)")
    ax_att.set_ylabel("roll, pitch (deg)")
    ax_yaw.set_ylabel("yaw (deg)")
    ax_yaw.set_xlabel("vehicle time (s)")
    for ax in (ax_pos, ax_att, ax_yaw):
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    ax_pos.set_title(title)
    fig.tight_layout()
    fig.savefig(output, dpi=100)
    plt.close(fig)


def run(args: argparse.Namespace) -> int:
    columns, texts = read_flight(args.csv)
    missing = [c for c in ("time_s", "north_m", "east_m", "down_m", "roll_rad", "pitch_rad", "yaw_rad")
               if c not in columns]
    if missing:
        raise VehicleError(f"{args.csv} lacks the columns {', '.join(missing)}")
    output = args.output or args.csv.with_suffix(".png")
    duration = columns["time_s"][-1] - columns["time_s"][0]
    failures = sum(is_failure(s, x) for _, s, x in texts)
    progress(f"{len(columns['time_s'])} rows over {duration:.1f} s, {failures} failure marker(s)")
    plot(columns, texts, output, f"{args.csv.name}: {duration:.1f} s" if math.isfinite(duration) else args.csv.name)
    print(output)
    return EXIT_OK


def main(argv: list[str] | None = None) -> int:
    return run_main(run, build_parser(), argv)


if __name__ == "__main__":
    raise SystemExit(main())
