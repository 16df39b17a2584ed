"""``companion config show [--config FILE] [--json]`` and ``companion config check FILE [--json]``.

``show`` prints the effective configuration (the file's values over the defaults, every key) as TOML, or
as one JSON object; ``check`` names every bad key of a file (unknown keys, wrong types, impossible
values), one per line, and exits 1 when there is any (see :mod:`companion.settings`).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    show = sub.add_parser("show", help="print the effective config (defaults, or FILE over them)")
    show.add_argument("--config", type=Path, default=None, metavar="FILE.toml", help="config file to apply")
    show.add_argument("--json", action="store_true", help="print one JSON object instead of TOML")
    check = sub.add_parser("check", help="name every bad key of a config file")
    check.add_argument("file", type=Path, metavar="FILE.toml")
    check.add_argument("--json", action="store_true", help="print {\"file\", \"ok\", \"problems\"} as JSON")


def run(args: argparse.Namespace) -> int:
    from companion.config import dumps_toml
    from companion.settings import check_settings, load_settings

    if args.action == "show":
        data = load_settings(args.config).to_dict()
        print(json.dumps(data) if args.json else dumps_toml(data), end="\n" if args.json else "")
        return 0
    problems = check_settings(args.file)
    if args.json:
        print(json.dumps({"file": str(args.file), "ok": not problems, "problems": problems}))
    elif problems:
        print(f"{args.file}: {len(problems)} problem(s)")
        for p in problems:
            print(f"  {p}")
    else:
        print(f"{args.file}: ok")
    return 1 if problems else 0
