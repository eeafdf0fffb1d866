"""``coopmanip schema [-o FILE]``: the JSON Schema of a scenario file.

The schema is generated from the typed models (:mod:`coopmanip.scenario.models`), so an
editor that validates TOML against JSON Schema (taplo, Even Better TOML) checks a scenario
file with the same fields, ranges and kinds as ``coopmanip run``.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from coopmanip.errors import OutputError

__all__ = ["add_parser"]


def _write(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary sibling renamed into place."""
    if path.is_dir():
        raise OutputError(f"{path}: is a directory; -o takes a file name")
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
    except OSError as exc:
        raise OutputError(f"{path}: cannot be written ({exc.strerror or exc})") from None
    finally:
        tmp.unlink(missing_ok=True)


def _cmd_schema(args: argparse.Namespace) -> int:
    from coopmanip.scenario.schema import json_schema_text

    text = json_schema_text()
    if args.out is None:
        sys.stdout.write(text)
        return 0
    if not str(args.out).strip():
        raise OutputError("-o: empty path; give the file to write")
    _write(Path(args.out), text)
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


def add_parser(sub) -> None:
    """Add ``schema`` to the ``coopmanip`` sub-parsers."""
    p = sub.add_parser(
        "schema",
        help="print the JSON Schema of a scenario file (for editors: taplo, Even Better TOML)",
    )
    p.add_argument("--out", "-o", metavar="FILE", default=None, help="write it to FILE")
    p.set_defaults(func=_cmd_schema)
