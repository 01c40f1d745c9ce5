"""`fcsim campaign SPEC.toml`: fly a fault-injection campaign, store one row per case, draw where it survives.

    fcsim campaign campaigns/smoke.toml --out runs/smoke              # local pool, one worker per core
    fcsim campaign campaigns/envelope.toml --workers 2 --resume       # go on after a kill or Ctrl-C
    fcsim campaign campaigns/smoke.toml --dask local:2                # a Dask LocalCluster of 2 workers
    fcsim campaign campaigns/smoke.toml --dask tcp://scheduler:8786   # an existing Dask cluster
    fcsim campaign campaigns/smoke.toml --processes                   # each case through the two SITL processes
    fcsim campaign campaigns/smoke.toml --out runs/smoke --report-only  # redraw summary and plots, fly nothing

The spec format, the axes and the columns are in docs/campaigns.md.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from fcsim.commands.common import CommandError

EPILOG = """\
On a Dask cluster of other machines (fcsim installed on each, same version):
  scheduler host:  dask scheduler                      (listens on tcp://HOST:8786)
  each worker:     dask worker tcp://HOST:8786 --nworkers N --nthreads 1
  here:            fcsim campaign SPEC.toml --dask tcp://HOST:8786
Exit status: 0 done, 2 bad spec or options (nothing written), 130 interrupted (rows kept: --resume continues)."""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("campaign", help="fly a fault-injection campaign (thousands of seeded flights) and map survival",
                       description="Expand a campaign spec into cases, fly each (in-process by default, or through "
                       "the SITL processes), score it, append one row per case to DIR/results.parquet, and write "
                       "DIR/summary.json and survival plots.", epilog=EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("spec", metavar="SPEC.toml", type=Path, help="the campaign spec (see docs/campaigns.md)")
    p.add_argument("--out", type=Path, metavar="DIR", help="output directory (default: runs/<campaign name>)")
    p.add_argument("--workers", type=int, metavar="N", help="local pool size (default: this machine's cores)")
    p.add_argument("--dask", metavar="ADDRESS", help="fly on a Dask cluster: a scheduler address (tcp://HOST:8786) "
                   "or local:N (a LocalCluster of N workers started here)")
    p.add_argument("--processes", action="store_true",
                   help="fly each case through a physics and a flight-controller process (lockstep, --speed max)")
    p.add_argument("--resume", action="store_true", help="continue the campaign stored in DIR (skip its cases)")
    p.add_argument("--report-only", action="store_true", help="redraw DIR's summary and plots; fly nothing")
    p.add_argument("--no-plots", action="store_true", help="write the rows and the summary only")
    p.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from fcsim.campaign import CampaignError, SpecError, backend_for, load_spec, redraw, run_campaign

    if args.workers is not None and args.dask is not None:
        raise CommandError("--workers is for the local pool; with --dask the cluster's workers fly the cases")
    try:
        spec = load_spec(args.spec)
        out = args.out if args.out is not None else Path("runs") / spec.name
        if args.report_only:
            outcome = redraw(out, plots=not args.no_plots)
        else:
            backend = backend_for(args.workers, args.dask, args.processes)
            print(f"campaign {spec.name}: {args.spec} -> {out}/ on a {backend.description}"
                  + (", each case through the SITL processes" if args.processes else ""), file=sys.stderr)
            outcome = run_campaign(spec, out, backend, resume=args.resume, plots=not args.no_plots)
    except (SpecError, CampaignError, ValueError) as exc:
        raise CommandError(str(exc)) from None
    except KeyboardInterrupt:
        print(f"fcsim campaign: interrupted; every finished case is stored in {out}/. Resume with:\n"
              f"  fcsim campaign {args.spec} --out {out} --resume", file=sys.stderr)
        return 130
    summary = outcome.summary
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(summary_text(summary, outcome))
    return 0


def summary_text(summary: dict, outcome) -> str:
    """A few lines for the terminal: totals, outcomes, per-axis survival, where the files are."""
    rate = summary["survival_rate"]
    lines = [f"campaign {summary['campaign']} ({summary['scenario']}): {summary['survived']} of {summary['cases']} "
             f"cases survived ({100 * rate:.1f} %)" if rate is not None else f"campaign {summary['campaign']}: no case",
             f"  flown now {outcome.flown}, stored before {outcome.skipped}, {outcome.wall_s:.1f} s"
             + (f" ({summary['cases_per_minute']} cases/min)" if summary.get("cases_per_minute") else ""),
             "  outcomes: " + ", ".join(f"{k} {v}" for k, v in summary["outcomes"].items())]
    for axis, groups in summary["per_axis"].items():
        parts = [f"{g['value']} {100 * g['survival_rate']:.0f} %" for g in groups if g["survival_rate"] is not None]
        lines.append(f"  {axis}: " + ", ".join(parts))
    directories = sorted({str(p.parent) for p in outcome.outputs})
    lines.append(f"  outputs: {len(outcome.outputs)} files in {', '.join(directories)}/")
    return "\n".join(lines)
