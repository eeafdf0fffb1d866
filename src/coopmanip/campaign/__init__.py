"""Campaigns: many trials of one scenario family, run in parallel, resumable, one table.

- :mod:`~coopmanip.campaign.spec`: the campaign file (TOML) and its expansion into trials;
- :mod:`~coopmanip.campaign.trial`: one trial (simulate, collect metrics; runs on a worker);
- :mod:`~coopmanip.campaign.executors`: local processes or a Dask cluster, one interface;
- :mod:`~coopmanip.campaign.table`: the Parquet results table (per-trial fragments,
  compacted atomically);
- :mod:`~coopmanip.campaign.sweep`: run a campaign into a directory (``coopmanip sweep``);
- :mod:`~coopmanip.campaign.summarize`: statistics and figures (``coopmanip summarize``).
"""

from __future__ import annotations

__all__ = ["load_campaign", "sweep", "read_table"]


def __getattr__(name: str):  # lazy: importing the package must stay cheap
    if name == "load_campaign":
        from coopmanip.campaign.spec import load_campaign

        return load_campaign
    if name == "sweep":
        from coopmanip.campaign.sweep import sweep

        return sweep
    if name == "read_table":
        from coopmanip.campaign.table import read_table

        return read_table
    raise AttributeError(name)
