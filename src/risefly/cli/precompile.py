"""``risefly precompile``: compile every engine once, on all cores (:mod:`risefly.precompile`)."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``precompile``."""
    p = subparsers.add_parser(
        "precompile",
        help="compile every engine now, in parallel, so later runs start at once (done once per install)",
    )
    p.add_argument("--jobs", type=int, default=None, help="worker processes (default: the CPU count)")
    p.add_argument("--force", action="store_true", help="run even if already done for this install")
    p.add_argument("--json", action="store_true", help="print the seconds per group as one JSON object")
    return p


def run(args: argparse.Namespace) -> int:
    """Run ``risefly precompile``."""
    from risefly.errors import InputError
    from risefly.precompile import precompile

    if args.jobs is not None and args.jobs < 1:
        raise InputError(f"--jobs must be at least 1, got {args.jobs}")
    try:
        res = precompile(args.jobs, force=args.force)
    except RuntimeError as exc:
        sys.stderr.write(f"risefly: error: {exc}\n")
        return 1
    if args.json:
        print(json.dumps({"already_done": not res, "groups": res}))
    elif not res:
        print("already compiled for this install (use --force to redo)")
    else:
        for group, r in res.items():
            print(f"{group:>9}: {r['compiled']:3d} compiled or loaded in {r['seconds']:6.1f} s")
    return 0
