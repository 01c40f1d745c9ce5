"""`fcsim scenario NAME`: a scripted headless flight (the paper's cases among them), scored, logged, plotted.

    fcsim scenario --list
    fcsim scenario paper-case1 --controller both --out runs/case1 --json

Runs in-process (fcsim.runner.run_scenario), shows progress on stderr, prints a scores table (or one JSON
object on stdout with --json) and writes a CSV log per run, the figures and a scores JSON to --out
(default runs/<scenario>/).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from fcsim.commands.common import CommandError, check_vehicle, format_table

CONTROLLER_CHOICES = ("lqi", "mpc", "both")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "scenario",
        help="run a scripted headless flight (e.g. paper-case1) and score it",
        description="Run a scripted headless flight in-process, score it against its references "
        "(docs/scoring.md), and write a CSV log, plots and a scores JSON.",
    )
    p.add_argument("name", nargs="?", metavar="NAME", help="scenario to run (see --list)")
    p.add_argument("--list", action="store_true", help="list the scenarios with their descriptions and exit")
    p.add_argument("--controller", choices=CONTROLLER_CHOICES, default="lqi",
                   help="reduced-attitude controller after a failure; both = lqi then mpc (default: lqi)")
    p.add_argument("--vehicle", default="mueller2014",
                   help="vehicle preset (mueller2014, paper_table2) or an airframe .toml path (default: mueller2014)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the run (default: 0)")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="directory for the outputs (default: runs/<scenario>/)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout instead of a table")
    p.add_argument("--no-plots", action="store_true", help="write the CSV logs and scores only")
    p.add_argument("--processes", action="store_true",
                   help="fly through the two SITL processes over zenoh in lockstep (same trajectory as in-process)")
    p.add_argument("--instance", type=int, default=0,
                   help="with --processes: the SITL instance N to use (offsets its ports and keys; default 0)")
    p.set_defaults(run=run)


def list_text(scenarios: dict[str, Any]) -> str:
    """The --list output: name, duration and description, aligned."""
    width = max((len(n) for n in scenarios), default=0)
    lines = []
    for name, sc in scenarios.items():
        lines.append(f"{name:<{width}}  {getattr(sc, 'duration_s', float('nan')):6.1f} s  {sc.description}")
    return "\n".join(lines)


def fly(name: str, controller: str, vehicle: str, seed: int, label: str | None = None,
        processes: bool = False, instance: int = 0) -> Any:
    """One run via fcsim.runner.run_scenario with a progress bar on stderr (or through the SITL processes)."""
    from fcsim.progress import ProgressBar
    from fcsim.runner import run_scenario

    if processes:
        from fcsim.sitl.launcher import LaunchError, run_in_processes

        print(f"{label or name}: flying through the physics and flight-controller processes (lockstep)",
              file=sys.stderr)
        try:
            return run_in_processes(name, controller=controller, vehicle=vehicle, seed=seed, instance=instance)
        except LaunchError as exc:
            raise CommandError(str(exc)) from None

    bar = ProgressBar(label or f"{name} {controller} {vehicle}", stream=sys.stderr)
    try:
        return run_scenario(name, controller=controller, vehicle=vehicle, seed=seed, progress=bar)
    finally:
        bar.close()


def _fmt(value: Any, spec: str) -> str:
    if value is None:
        return "-"
    try:
        return format(value, spec)
    except (TypeError, ValueError):
        return str(value)


def scores_table(runs: list[dict]) -> str:
    """Aligned text table of run records (as made by fcsim.report.run_record)."""
    headers = ("controller", "outcome", "MSE3 m^2", "MSE x", "MSE y", "MSE z", "RMSE3 m", "vs proto m^2",
               "max err m", "cmd min N", "cmd max N", "limits", "wall s")
    rows = []
    for r in runs:
        s = r["scores"]
        limits = {True: "ok", False: "EXCEEDED", None: "-"}[r.get("rotor_limits_ok")]
        rows.append((
            r["controller"].upper(), str(r["outcome"] or "-"),
            _fmt(s["mse3"], ".4f"), _fmt(s["mse_x"], ".4f"), _fmt(s["mse_y"], ".4f"), _fmt(s["mse_z"], ".4f"),
            _fmt(s["rmse3"], ".4f"), _fmt(s["mse3_vs_prototype"], ".4f"),
            _fmt(s["max_position_error_m"], ".3f"),
            _fmt(s["thrust_running_min_n"], ".3f"), _fmt(s["thrust_running_max_n"], ".3f"),
            limits, _fmt(r["wall_time_s"], ".1f"),
        ))
    return format_table(headers, rows)


def run(args: argparse.Namespace) -> int:
    from fcsim.scenarios import SCENARIOS

    if args.list:
        print(list_text(SCENARIOS))
        return 0
    if args.name is None:
        raise CommandError(f"give a scenario NAME (or --list); available: {', '.join(SCENARIOS)}")
    if args.name not in SCENARIOS:
        raise CommandError(f"unknown scenario {args.name!r}; available: {', '.join(SCENARIOS)}")
    check_vehicle(args.vehicle)
    if not 0 <= args.instance <= 500:
        raise CommandError("--instance must be within 0..500")

    from fcsim import metrics, report

    scenario = SCENARIOS[args.name]
    controllers = ["lqi", "mpc"] if args.controller == "both" else [args.controller]
    out_dir = args.out if args.out is not None else Path("runs") / args.name
    t_end = float(getattr(scenario, "duration_s", 25.0))

    results = []
    for i, controller in enumerate(controllers):
        label = f"{args.name} {controller.upper()} {args.vehicle}"
        if len(controllers) > 1:
            label += f" ({i + 1}/{len(controllers)})"
        results.append(fly(args.name, controller, args.vehicle, args.seed, label, processes=args.processes,
                           instance=args.instance))
    scores = [metrics.score(r.log, t_end=t_end) for r in results]
    outputs = report.write_run_outputs(results, out_dir, plots=not args.no_plots, scores=scores)
    records = [report.run_record(r, s) for r, s in zip(results, scores, strict=True)]

    if args.json:
        doc: dict[str, Any] = {
            "scenario": args.name,
            "vehicle": args.vehicle,
            "seed": args.seed,
            "runs": [
                {key: r[key] for key in
                 ("controller", "outcome", "outcome_text", "rotor_limits_ok", "scores", "wall_time_s")}
                for r in records
            ],
            "outputs": [str(p) for p in outputs],
        }
        if len(records) == 1:
            for key, value in records[0]["scores"].items():
                doc.setdefault(key, value)
        print(json.dumps(doc, indent=2))
        return 0

    print(f"{args.name} on {args.vehicle}, seed {args.seed}: {scenario.description}")
    print(f"scored against the raw references at {scores[0].rate_hz:g} Hz over "
          f"{scores[0].t_start:g}..{scores[0].t_end:g} s ({scores[0].samples} samples); prototype "
          f"w_n = {scores[0].natural_frequency_rad_s:g} rad/s, zeta = {scores[0].damping:g}")
    print()
    print(scores_table(records))
    print()
    for r, s in zip(records, scores, strict=True):
        text = f"{r['controller'].upper()}: {r['outcome_text'] or r['outcome']}"
        if not s.complete:
            text += f" (log ends early: {s.samples} samples scored)"
        print(text)
    print(f"outputs in {out_dir}/ ({len(outputs)} files)")
    return 0
