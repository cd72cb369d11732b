"""Regenerate every committed report at once, or check that they are up to date.

Each folder under --results that holds runs has its report in <folder>/report/, made by
`python evaluate.py report --runs <folder> --out <folder>/report`. This script runs that for all of them:

    python benchmarks/reports.py            # rewrite results/*/report from the committed runs
    python benchmarks/reports.py --check    # rebuild them in a temporary folder and compare, byte for byte

--check exits 1 and names each file that differs or is missing, so a report that was not regenerated
after a run landed is caught (CI runs it through tests/test_sweep_report.py). PNGs are compared too:
with the pinned matplotlib they come out byte for byte the same; elsewhere --no-check-plots compares the
tables only.
"""

from __future__ import annotations

import glob
import os
import sys
import tempfile
from dataclasses import dataclass

import tyro

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from common.files import InputError  # noqa: E402
from common.report import ReportArgs, report  # noqa: E402


@dataclass
class Args:
    results: str = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "results")
    """the folder whose sub-folders each hold runs and their report/"""
    check: bool = False
    """compare freshly built reports with the committed ones instead of rewriting them"""
    check_plots: bool = True
    """with --check, compare the PNGs as well as the tables"""


def result_folders(results: str) -> list[str]:
    """The sub-folders of `results` that hold at least one run (a config.json below them)."""
    if not os.path.isdir(results):
        raise InputError(f"--results {results}: not a folder")
    folders = []
    for folder in sorted(glob.glob(os.path.join(results, "*", ""))):
        if glob.glob(os.path.join(folder, "**", "config.json"), recursive=True):
            folders.append(os.path.normpath(folder))
    return folders


def compare(committed: str, fresh: str, check_plots: bool) -> list[str]:
    """The problems between a committed report folder and a fresh one: files that differ, are missing or are extra."""
    suffixes = (".md", ".csv", ".png") if check_plots else (".md", ".csv")
    names = lambda folder: {n for n in os.listdir(folder) if n.endswith(suffixes)} if os.path.isdir(folder) else set()  # noqa: E731
    old, new = names(committed), names(fresh)
    problems = [f"{committed}/{n}: not committed" for n in sorted(new - old)]
    problems += [f"{committed}/{n}: no longer made by the report" for n in sorted(old - new)]
    for name in sorted(old & new):
        with open(os.path.join(committed, name), "rb") as a, open(os.path.join(fresh, name), "rb") as b:
            if a.read() != b.read():
                problems.append(f"{committed}/{name}: differs from what the committed runs give")
    return problems


def main(args: Args) -> int:
    folders = result_folders(args.results)
    problems = []
    with tempfile.TemporaryDirectory() as scratch:
        for folder in folders:
            out = os.path.join(scratch, os.path.basename(folder)) if args.check else os.path.join(folder, "report")
            written, skipped = report(ReportArgs(runs=folder, out=out))
            if skipped:
                problems += [f"{folder}: run skipped: {reason}" for reason in skipped]
            if args.check:
                problems += compare(os.path.join(folder, "report"), out, args.check_plots)
            else:
                print(f"{folder}/report: {len(written)} files")
    for problem in problems:
        print(problem)
    if args.check:
        print(f"{len(folders)} reports checked: " + ("all up to date" if not problems else f"{len(problems)} problem(s)"))
    return 1 if problems else 0


if __name__ == "__main__":
    try:
        sys.exit(main(tyro.cli(Args)))
    except InputError as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(2)
