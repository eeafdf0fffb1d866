"""``coopmanip sweep`` and ``coopmanip summarize``.

``coopmanip sweep CAMPAIGN --out DIR [--workers N] [--scheduler ADDRESS]``: run a
campaign file (or a shipped campaign, ``coopmanip sweep --list``). Exit 0 when every trial
is in the table and none failed, 1 when some failed (the table has their messages), 130
on Ctrl-C and 143 on SIGTERM (finished trials are kept; run again to resume).

``coopmanip summarize DIR [--metric KEY]...``: ``DIR/SUMMARY.md`` and figures.
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

__all__ = ["add_parser", "exit_code"]


def exit_code(result) -> int:
    """The exit status of a finished or interrupted sweep (see the module docstring)."""
    if result.interrupted:
        return 128 + (result.signal or signal.SIGINT)
    return 1 if result.counts.get("failed", 0) else 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from coopmanip.campaign.spec import list_campaigns, load_campaign
    from coopmanip.campaign.sweep import sweep

    if args.list or not args.campaign:
        for name, desc in list_campaigns().items():
            print(f"{name:<16}  {desc}")
        return 0 if args.list else 2
    if not args.out:
        from coopmanip.errors import CoopmanipError

        raise CoopmanipError("sweep: --out DIR is required")
    if args.workers is not None and args.workers < 1:
        from coopmanip.errors import CoopmanipError

        raise CoopmanipError(f"--workers must be >= 1, got {args.workers}")
    campaign = load_campaign(args.campaign, overrides=args.set, seeds=args.seeds)
    result = sweep(
        campaign, Path(args.out), workers=args.workers, scheduler=args.scheduler,
        quiet=args.quiet, retry_failed=args.retry_failed,
    )  # fmt: skip
    table = Path(args.out) / "results.parquet"
    counts = ", ".join(f"{k} {v}" for k, v in sorted(result.counts.items())) or "none"
    if result.interrupted:
        print(
            f"interrupted: {sum(result.counts.values())} of {result.total} trials in {table} "
            f"({counts}); run the same command again to resume",
            file=sys.stderr,
        )
    elif not args.quiet:
        print(
            f"wrote {table}: {result.total} trials ({counts}; {result.ran} run now, "
            f"{result.reused} reused) in {result.elapsed_s:.1f} s"
        )
    if not result.interrupted and result.counts.get("failed", 0):
        print(
            f"coopmanip: error: {result.counts['failed']} trials failed; their messages are "
            f"in the 'error' column of {table}",
            file=sys.stderr,
        )
    return exit_code(result)


def _cmd_summarize(args: argparse.Namespace) -> int:
    from coopmanip.campaign.summarize import summarize

    path = summarize(Path(args.dir), args.metric or None, figures=not args.no_figures)
    if not args.quiet:
        sys.stdout.write(path.read_text(encoding="utf-8"))
        print(f"wrote {path}")
    return 0


def add_parser(sub) -> None:
    """Add ``sweep`` and ``summarize`` to the ``coopmanip`` sub-parsers."""
    sw = sub.add_parser(
        "sweep", help="run a campaign (many trials) into one Parquet table, resumable"
    )
    sw.add_argument("campaign", nargs="?", help="campaign .toml file or shipped campaign name")
    sw.add_argument("--out", "-o", help="campaign directory (results.parquet, runs)")
    sw.add_argument(
        "--workers", "-j", type=int, default=None,
        help="trials at once (default: one per CPU; 1 runs in this process; with "
        "--scheduler local: the LocalCluster's workers)",
    )  # fmt: skip
    sw.add_argument(
        "--scheduler", default=None, metavar="ADDRESS",
        help="run on a Dask cluster: a scheduler address (tcp://host:8786) or 'local'",
    )  # fmt: skip
    sw.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE",
        help="override a scenario field in every trial (repeatable; changes trial ids)",
    )  # fmt: skip
    sw.add_argument("--seeds", type=int, default=None, help="seeds per point (replaces the file's)")
    sw.add_argument(
        "--retry-failed", action="store_true", help="run trials recorded as failed again"
    )
    sw.add_argument("--list", action="store_true", help="list the shipped campaigns")
    sw.add_argument("--quiet", "-q", action="store_true", help="no progress bar or summary")
    sw.set_defaults(func=_cmd_sweep)

    su = sub.add_parser("summarize", help="statistics and figures of a campaign directory")
    su.add_argument("dir", help="campaign directory written by 'sweep'")
    su.add_argument(
        "--metric", "-m", action="append", default=[], metavar="KEY",
        help="metric to summarize (key of metrics.json; repeatable; default: the campaign's)",
    )  # fmt: skip
    su.add_argument("--no-figures", action="store_true", help="only SUMMARY.md")
    su.add_argument("--quiet", "-q", action="store_true", help="do not print the summary")
    su.set_defaults(func=_cmd_summarize)
