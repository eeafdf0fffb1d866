"""Imported once by the local pool's server process, before it forks the workers: loads
coopmanip and its compiled kernels (from numba's cache, compiling them if the cache is
cold) so that every worker starts with them in memory instead of loading them itself."""

from __future__ import annotations

from coopmanip.campaign.trial import warm_up

try:
    warm_up()
except Exception:  # noqa: BLE001 - a worker then loads the kernels itself, or reports why
    pass
