"""Measurement campaigns: many runs in one command, in parallel locally or on a Dask cluster.

A *manifest* (CSV; column ``run`` = each run's TOML path relative to the manifest, every other
column metadata) lists the runs; :func:`run_campaign` (``effprof batch MANIFEST.csv -o OUT``)
processes them into a campaign folder with one table row per manifest row, resuming where an
earlier, interrupted batch stopped. Modules, one concept each: :mod:`.manifest` (what to run),
:mod:`.inputs` (a run's files, local or URL, and their fingerprint), :mod:`.task` (one run in a
worker), :mod:`.executors` (local processes or Dask), :mod:`.store` (the campaign folder),
:mod:`.table` (the table's columns), :mod:`.summary` (grouped summaries, figures) and
:mod:`.runner` (the whole campaign).
"""

from __future__ import annotations

from effprof.campaign.executors import MissingDask, SchedulerUnavailable
from effprof.campaign.manifest import Manifest, ManifestError, RunSpec, read_manifest
from effprof.campaign.runner import CampaignResult, default_workers, run_campaign
from effprof.campaign.store import FolderError

__all__ = [
    "CampaignResult",
    "FolderError",
    "Manifest",
    "ManifestError",
    "MissingDask",
    "RunSpec",
    "SchedulerUnavailable",
    "default_workers",
    "read_manifest",
    "run_campaign",
]
