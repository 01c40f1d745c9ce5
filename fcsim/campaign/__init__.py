"""Fault-injection campaigns: thousands of seeded flights over a flight envelope, and where the vehicle survives.

A campaign is a spec (TOML, fcsim.campaign.spec) -> cases (fcsim.campaign.cases) -> one row per case
(fcsim.campaign.flight.fly_case), flown on a backend (fcsim.campaign.backends: a local process pool or a Dask
cluster), stored in DIR/results.parquet (fcsim.campaign.store), summarised and plotted from the stored rows
(fcsim.campaign.report). The command line is `fcsim campaign SPEC.toml --out DIR`; the format is in
docs/campaigns.md.

    from fcsim.campaign import LocalPool, load_spec, run_campaign
    outcome = run_campaign(load_spec("campaigns/smoke.toml"), "runs/smoke", LocalPool(2))
    print(outcome.summary["survival_rate"])
"""

from fcsim.campaign.backends import DaskCluster, LocalPool, backend_for
from fcsim.campaign.cases import Case
from fcsim.campaign.flight import fly_case
from fcsim.campaign.run import CampaignError, Outcome, redraw, run_campaign
from fcsim.campaign.spec import Spec, SpecError, expand, load_spec, parse_spec
from fcsim.campaign.store import read_rows

__all__ = ["Case", "CampaignError", "DaskCluster", "LocalPool", "Outcome", "Spec", "SpecError", "backend_for",
           "expand", "fly_case", "load_spec", "parse_spec", "read_rows", "redraw", "run_campaign"]
