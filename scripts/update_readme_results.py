"""Paste results/ppo/headline.md (written by baselines/report.py) into README.md between the
``<!-- results:begin -->`` and ``<!-- results:end -->`` markers.

    python scripts/update_readme_results.py           # rewrite the README's block
    python scripts/update_readme_results.py --check   # exit 1 when the block differs from the table
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BEGIN, END = "<!-- results:begin -->", "<!-- results:end -->"


def pasted(readme: str, table: str) -> str:
    """``readme`` with the text between the markers replaced by ``table``."""
    head, sep, rest = readme.partition(BEGIN)
    body, sep2, tail = rest.partition(END)
    if not sep or not sep2:
        raise ValueError(f"README.md lacks the markers {BEGIN} ... {END}")
    return f"{head}{BEGIN}\n{table.strip()}\n{END}{tail}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--readme", type=Path, default=ROOT / "README.md")
    ap.add_argument("--table", type=Path, default=ROOT / "results" / "ppo" / "headline.md")
    ap.add_argument("--check", action="store_true", help="only check that the README holds the current table")
    args = ap.parse_args(argv)
    readme = args.readme.read_text()
    new = pasted(readme, args.table.read_text())
    if args.check:
        if new != readme:
            print(f"{args.readme} is out of date: run python scripts/update_readme_results.py", file=sys.stderr)
            return 1
        return 0
    if new != readme:
        args.readme.write_text(new)
    return 0


if __name__ == "__main__":
    sys.exit(main())
