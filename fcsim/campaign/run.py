"""Running a campaign: spec -> cases -> rows in DIR, then the summary and the plots drawn from the stored rows.

    from fcsim.campaign import load_spec, run_campaign, LocalPool
    summary = run_campaign(load_spec("campaigns/smoke.toml"), "runs/smoke", LocalPool(2))

DIR gets spec.toml (a copy of the spec), results.parquet (one row per case), summary.json and the plots. A
directory that holds rows already is continued only with resume=True, and only with the same spec: every stored
case_id is skipped, so a killed campaign, resumed, ends with every case exactly once.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, replace
from pathlib import Path

from fcsim.campaign.backends import DaskCluster, LocalPool
from fcsim.campaign.progress import CampaignProgress
from fcsim.campaign.report import draw_report, summarise
from fcsim.campaign.spec import Spec, SpecError, expand, parse_spec
from fcsim.campaign.store import ResultStore, read_rows

SPEC_COPY = "spec.toml"
SUMMARY = "summary.json"
FOLD_EVERY_S = 5.0  # fold the journal into results.parquet at most this often while running


class CampaignError(RuntimeError):
    """A campaign that cannot start or go on as asked (the message says why, in one line)."""


@dataclass
class Outcome:
    """What a run of run_campaign did."""

    summary: dict
    flown: int  # cases flown by this run
    skipped: int  # cases already stored (resume)
    wall_s: float
    outputs: list[Path]


def run_campaign(spec: Spec, out: str | Path, backend: LocalPool | DaskCluster, *, resume: bool = False,
                 plots: bool = True, show_progress: bool = True) -> Outcome:
    """Fly every case of `spec` not yet stored in `out` on `backend`; store, summarise and plot. A KeyboardInterrupt
    stops the backend and leaves every finished row stored (it propagates: resume later with resume=True)."""
    out = Path(out)
    cases = expand(spec)
    store = ResultStore(out)
    _check_directory(spec, out, store, resume)
    out.mkdir(parents=True, exist_ok=True)
    (out / SPEC_COPY).write_text(spec.source)
    store.open()
    order = [c.case_id for c in cases]
    wanted = set(order)
    todo = [c for c in cases if c.case_id not in store.case_ids]
    skipped = len(cases) - len(todo)
    progress = CampaignProgress(f"campaign {spec.name}", len(cases), skipped) if show_progress else None
    started = time.monotonic()
    folded_at = started

    def on_row(row: dict) -> None:
        nonlocal folded_at
        store.add(row)
        if progress is not None:
            progress.update(row)
        now = time.monotonic()
        if now - folded_at >= FOLD_EVERY_S:
            store.fold(order)
            folded_at = now

    try:
        if todo:
            backend.run(todo, on_row)
    finally:
        if progress is not None:
            progress.close()
        store.fold(order)
        store.close()
    wall = time.monotonic() - started
    rows = [r for r in read_rows(out) if r["case_id"] in wanted]
    summary = summarise(spec, rows, wall_s=wall, flown=len(todo), backend=backend.description)
    (out / SUMMARY).write_text(json.dumps(summary, indent=2, allow_nan=False, default=_json_default) + "\n")
    outputs = [out / SPEC_COPY, store.results, out / SUMMARY]
    if plots:
        outputs += draw_report(spec, rows, out)
    return Outcome(summary, len(todo), skipped, wall, outputs)


def redraw(out: str | Path, plots: bool = True) -> Outcome:
    """Summary and plots of a campaign directory from its stored rows alone (nothing is flown)."""
    out = Path(out)
    try:
        spec = parse_spec((out / SPEC_COPY).read_text(), str(out / SPEC_COPY))
    except OSError as exc:
        raise CampaignError(f"{out}: no campaign here ({SPEC_COPY}: {exc.strerror or exc})") from None
    rows = read_rows(out)
    if not rows:
        raise CampaignError(f"{out}: no results stored yet")
    previous = _previous_summary(out)
    summary = summarise(spec, rows, wall_s=previous.get("wall_s", 0.0), flown=previous.get("flown", 0),
                        backend=previous.get("backend", ""))
    (out / SUMMARY).write_text(json.dumps(summary, indent=2, allow_nan=False, default=_json_default) + "\n")
    outputs = [out / SUMMARY] + (draw_report(spec, rows, out) if plots else [])
    return Outcome(summary, 0, len(rows), 0.0, outputs)


def _check_directory(spec: Spec, out: Path, store: ResultStore, resume: bool) -> None:
    if out.exists() and not out.is_dir():
        raise CampaignError(f"--out {out}: not a directory")
    if not store.exists():
        return
    if not resume:
        raise CampaignError(f"{out} holds results already: --resume continues that campaign, or choose another --out")
    try:
        stored = parse_spec((out / SPEC_COPY).read_text(), str(out / SPEC_COPY))
    except (OSError, SpecError) as exc:
        raise CampaignError(f"{out}: cannot resume: its {SPEC_COPY} is unreadable ({exc})") from None
    if _key(stored) != _key(spec):
        raise CampaignError(f"{out}: cannot resume with a different spec (its cases differ from {out / SPEC_COPY}'s)")


def _key(spec: Spec) -> Spec:
    """What makes two specs the same campaign: everything but the text and the plots."""
    return replace(spec, source="", maps=())


def _previous_summary(out: Path) -> dict:
    try:
        return json.loads((out / SUMMARY).read_text())
    except (OSError, ValueError):
        return {}


def _json_default(value):
    if hasattr(value, "item"):
        return value.item()
    raise TypeError(f"not JSON: {value!r}")
