"""coopmanip: decentralized cooperative manipulation of a planar load.

A team of networked mobile manipulators moves a planar load: each robot measures only the
velocity of its own contact point, talks only to its graph neighbours, and applies a force.
This package implements the controllers and the decentralized estimator of Petitti et al.
(Prop. III.1, Sec. IV), a compiled simulator, scenarios, results and figures.

Quick use::

    import coopmanip
    run = coopmanip.run("paper-n10", out="out/n10")     # simulate a preset or TOML file
    run = coopmanip.load_run("out/n10")                 # read a run directory back
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover
    from coopmanip.results import RunResult
    from coopmanip.scenario.models import Scenario

__all__ = ["load_run", "run", "__version__"]


def load_run(directory: str | Path) -> RunResult:
    """Read a run directory written by ``coopmanip run`` (see ``coopmanip.results``)."""
    from coopmanip.results import load_run as _load

    return _load(directory)


def run(
    scenario: str | Path | dict[str, Any] | Scenario,
    out: str | Path | None = None,
    overrides: list[str] | None = None,
    *,
    plots: bool = True,
    overwrite: bool = False,
) -> RunResult:
    """Simulate a scenario (preset name, TOML path, a raw or resolved dict, or a typed
    :class:`~coopmanip.scenario.models.Scenario`), with
    ``overrides`` (``"dotted.key=value"``, as ``--set``) applied; optionally save it to the
    run directory ``out`` (a non-empty one is refused unless ``overwrite``)."""
    from coopmanip.runner import run_scenario
    from coopmanip.scenario.loader import load_scenario, resolve_table
    from coopmanip.scenario.models import Scenario

    if isinstance(scenario, Scenario):
        resolved = resolve_table(scenario.as_dict(), list(overrides or []))
    elif isinstance(scenario, dict):
        resolved = resolve_table(scenario, list(overrides or []))
    else:
        resolved = load_scenario(scenario, overrides)
    return run_scenario(resolved, out, plots=plots, overwrite=overwrite)


def __getattr__(name: str) -> Any:
    """``coopmanip.__version__``: the installed distribution's version (``pyproject.toml``
    states it once), looked up when first asked."""
    if name == "__version__":
        from coopmanip.provenance import package_version

        return package_version()
    raise AttributeError(f"module 'coopmanip' has no attribute {name!r}")
