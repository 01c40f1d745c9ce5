"""`fcsim paper`: the paper's table reproduced beside the paper's own figures.

(a) Relaxed-hover equilibria for Case I (rotor 4 lost, rho = 0.5) and Case II (rotors 2 and 4 lost): the
    paper's printed values, ours recomputed for each vehicle (mueller2014 is the vehicle behind the paper's
    numbers; paper_table2 is the paper's own Table 2 quad).
(b) MSE3 (m^2, 100 Hz over 0..25 s, against the raw step references) and RMSE3 (m) for both cases and both
    controllers: the paper's figure beside ours, per vehicle. Flies 2 cases x 2 controllers x each vehicle.

Figures, CSV logs and the scores go to --out (default runs/paper/), with paper_table.json holding the lot.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from fcsim.commands.common import CommandError, check_vehicle, format_table
from fcsim.commands.scenario import fly

DEFAULT_VEHICLES = "mueller2014,paper_table2"
T_END_S = 25.0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "paper",
        help="the paper's equilibria and MSE table, reproduced beside the paper's own figures",
        description="Recompute the paper's relaxed-hover equilibria and fly its two cases with both "
        "controllers on each vehicle; print our figures beside the paper's.",
    )
    p.add_argument("--vehicles", default=DEFAULT_VEHICLES, metavar="V1,V2",
                   help=f"comma-separated vehicle presets (default: {DEFAULT_VEHICLES})")
    p.add_argument("--seed", type=int, default=0, help="random seed of every run (default: 0)")
    p.add_argument("--out", type=Path, default=Path("runs") / "paper", metavar="DIR",
                   help="directory for plots, logs and paper_table.json (default: runs/paper/)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout instead of tables")
    p.set_defaults(run=run)


def parse_vehicles(text: str) -> list[str]:
    """Validated, de-duplicated vehicle names from a comma-separated list (CommandError if bad)."""

    names = list(dict.fromkeys(v.strip() for v in text.split(",") if v.strip()))
    if not names:
        raise CommandError("--vehicles: give at least one vehicle")
    for name in names:
        check_vehicle(name)
    return names


def equilibrium_record(vehicle: str, case: str) -> tuple[dict, Any]:
    """Our relaxed hover for a vehicle and one of the paper's cases: (JSON-ready dict, hover or None)."""
    from fcsim import paper_reference
    from firmware_py.airframe import load_airframe
    from firmware_py.control.hover import solve_relaxed_hover

    ref = paper_reference.EQUILIBRIA[case]
    rho = ref.rho if ref.rho is not None else 0.5
    try:
        eq = solve_relaxed_hover(load_airframe(vehicle), list(ref.failed), rho=rho)
    except ValueError as exc:  # HoverError is a ValueError
        return {"failed": list(ref.failed), "error": str(exc)}, None
    record = {
        "failed": list(ref.failed),
        "rho": ref.rho,
        "thrust_n": [float(v) for v in eq.thrust_n],
        "omega_rad_s": [float(v) for v in eq.omega_rad_s],
        "axis": [float(v) for v in eq.axis],
    }
    coupling = getattr(eq, "coupling_constant", None)
    if coupling is not None:
        record["coupling_constant_1_s"] = float(coupling)
    return record, eq


def _num(value: float | None, spec: str) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    return format(value, spec)


def equilibria_table(equilibria: dict[str, dict[str, dict]], vehicles: list[str]) -> str:
    from fcsim import paper_reference

    headers = ("case", "source", "F1 N", "F2 N", "F3 N", "F4 N", "p rad/s", "q rad/s", "r rad/s",
               "n_x", "n_y", "n_z")
    rows = []
    for case, ref in paper_reference.EQUILIBRIA.items():
        label = ref.title.split(":")[0]
        rows.append((label, "paper", *(f"{v:g}" for v in (*ref.thrust_n, *ref.omega_rad_s, *ref.axis))))
        for vehicle in vehicles:
            rec = equilibria[vehicle][case]
            if "error" in rec:
                rows.append((label, vehicle, f"no hover: {rec['error']}", *[""] * 9))
                continue
            values = (*rec["thrust_n"], *rec["omega_rad_s"], *rec["axis"])
            rows.append((label, vehicle, *(f"{v:.4f}" for v in values)))
    return format_table(headers, rows)


def scores_table(scores: dict[str, dict[str, dict[str, dict]]], vehicles: list[str]) -> str:
    from fcsim import paper_reference

    headers: list[str] = ["case", "controller", "paper"]
    for vehicle in vehicles:
        headers += [f"{vehicle} MSE3", "/ paper", "RMSE3 m", "outcome"]
    rows = []
    for case in paper_reference.CASES:
        label = paper_reference.EQUILIBRIA[case].title.split(":")[0]
        for controller in paper_reference.CONTROLLERS:
            paper_mse = paper_reference.MSE[case][controller]
            row = [label, controller.upper(), f"{paper_mse:.4f}"]
            for vehicle in vehicles:
                s = scores[vehicle][case][controller]
                ratio = None if s["mse3"] is None else s["mse3"] / paper_mse
                row += [_num(s["mse3"], ".4f"), _num(ratio, ".2f"), _num(s["rmse3"], ".4f"),
                        str(s["outcome"])]
            rows.append(tuple(row))
    return format_table(tuple(headers), rows)


def run(args: argparse.Namespace) -> int:
    from fcsim import metrics, paper_reference, report

    vehicles = parse_vehicles(args.vehicles)

    equilibria: dict[str, dict[str, dict]] = {}
    hovers: dict[tuple[str, str], Any] = {}
    for vehicle in vehicles:
        equilibria[vehicle] = {}
        for case in paper_reference.CASES:
            equilibria[vehicle][case], hovers[vehicle, case] = equilibrium_record(vehicle, case)

    plan = [(v, c, k) for v in vehicles for c in paper_reference.CASES for k in paper_reference.CONTROLLERS]
    results = []
    for i, (vehicle, case, controller) in enumerate(plan):
        label = f"({i + 1}/{len(plan)}) {case} {controller.upper()} {vehicle}"
        results.append(fly(case, controller, vehicle, args.seed, label))
    run_scores = [metrics.score(r.log, t_end=T_END_S) for r in results]
    outputs = report.write_run_outputs(
        results, args.out, scores=run_scores, hover=[hovers[r.vehicle, r.scenario] for r in results]
    )

    scores: dict[str, dict[str, dict[str, dict]]] = {}
    records = []
    for r, s in zip(results, run_scores, strict=True):
        rec = report.run_record(r, s)
        records.append(rec)
        entry = dict(rec["scores"])
        entry.update({key: rec[key] for key in ("outcome", "outcome_text", "rotor_limits_ok", "wall_time_s")})
        scores.setdefault(r.vehicle, {}).setdefault(r.scenario, {})[r.controller] = entry

    doc = {
        "equilibria": equilibria,
        "scores": scores,
        "paper": paper_reference.as_dict(),
        "settings": {
            "seed": args.seed, "rate_hz": run_scores[0].rate_hz, "t_start_s": 0.0, "t_end_s": T_END_S,
            "prototype_natural_frequency_rad_s": run_scores[0].natural_frequency_rad_s,
            "prototype_damping": run_scores[0].damping,
        },
    }
    table_path = Path(args.out) / "paper_table.json"
    table_path.write_text(json.dumps(doc, indent=2) + "\n")
    outputs.append(table_path)

    if args.json:
        print(json.dumps({**doc, "outputs": [str(p) for p in outputs]}, indent=2))
        return 0

    print(tables_text(doc, vehicles))
    print()
    print(f"outputs in {args.out}/ ({len(outputs)} files, paper_table.json holds these tables)")
    return 0


def tables_text(doc: dict, vehicles: list[str]) -> str:
    """The human-readable form of a paper_table.json document (equilibria, then scores) for these vehicles."""
    from fcsim import metrics

    settings = doc["settings"]
    w_n, zeta = settings["prototype_natural_frequency_rad_s"], settings["prototype_damping"]
    t_end = settings["t_end_s"]
    floor = metrics.prototype_step_cost(w_n, zeta) * 6.25 / t_end
    return "\n".join([
        "Relaxed-hover equilibria (Case I: rotor 4 lost, rho = 0.5; Case II: rotors 2 and 4 lost);",
        "body rates p, q, r and primary axis n in body axes. The paper's numbers are from mueller2014.",
        "",
        equilibria_table(doc["equilibria"], vehicles),
        "",
        f"MSE3 = mean |p_ref - p|^2 (m^2) against the raw step references, {settings['rate_hz']:g} Hz over "
        f"0..{t_end:g} s (the paper prints its \"MSE\" in m);",
        f"a perfect second-order response (w_n = {w_n:g} rad/s, zeta = {zeta:g}) to the two steps would score "
        f"{floor:.3f} m^2.",
        "",
        scores_table(doc["scores"], vehicles),
    ])
