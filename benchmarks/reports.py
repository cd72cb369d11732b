"""Regenerate every committed report at once, or check that they are up to date.

Each folder under --results that holds runs has its report in <folder>/report/, made by
`python evaluate.py report --runs <folder> --out <folder>/report`. This script runs that for all of them:

    python benchmarks/reports.py            # rewrite results/*/report and results/summary from the committed runs
    python benchmarks/reports.py --check    # rebuild them in a temporary folder and compare, byte for byte

results/summary/ holds Table II across its envs, from the runs of results/table2: the headline figure
(headline.png), rliable's aggregate (aggregate.png) and a compact table (table2_compact.md), each with its csv.

Rewriting removes the tables and figures a folder's report no longer makes (a figure renamed, say).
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
from common.report import ReportArgs, collect_runs, report, write_summary  # noqa: E402

SUMMARY_SOURCE, SUMMARY_FOLDER = "table2", "summary"  # results/summary/ is drawn from results/table2/'s runs
REPORT_SUFFIXES = (".md", ".csv", ".png")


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
    suffixes = REPORT_SUFFIXES if check_plots else (".md", ".csv")
    def names(folder):
        return {n for n in os.listdir(folder) if n.endswith(suffixes)} if os.path.isdir(folder) else set()

    old, new = names(committed), names(fresh)
    problems = [f"{committed}/{n}: not committed" for n in sorted(new - old)]
    problems += [f"{committed}/{n}: no longer made by the report" for n in sorted(old - new)]
    for name in sorted(old & new):
        with open(os.path.join(committed, name), "rb") as a, open(os.path.join(fresh, name), "rb") as b:
            if a.read() != b.read():
                problems.append(f"{committed}/{name}: differs from what the committed runs give")
    return problems


def remove_stale(folder: str, written: list[str]) -> list[str]:
    """Delete the tables and figures in a generated folder that this build did not write (one renamed, or no
    longer drawn), so that the folder holds what the report makes and nothing else. Returns their names."""
    stale = sorted(n for n in os.listdir(folder) if n.endswith(REPORT_SUFFIXES) and n not in written)
    for name in stale:
        os.remove(os.path.join(folder, name))
    return stale


def main(args: Args) -> int:
    folders = result_folders(args.results)
    problems = []
    with tempfile.TemporaryDirectory() as scratch:
        for folder in folders:
            out = os.path.join(scratch, os.path.basename(folder)) if args.check else os.path.join(folder, "report")
            written, skipped = report(ReportArgs(runs=folder, out=out))
            problems += [f"{folder}: run skipped: {reason}" for reason in skipped]
            if args.check:
                problems += compare(os.path.join(folder, "report"), out, args.check_plots)
            else:
                removed = remove_stale(out, written)
                print(f"{folder}/report: {len(written)} files" + (f", removed {', '.join(removed)}" if removed else ""))
        source = os.path.join(os.path.normpath(args.results), SUMMARY_SOURCE)
        if source in folders:
            summary = os.path.join(os.path.normpath(args.results), SUMMARY_FOLDER)
            out = os.path.join(scratch, SUMMARY_FOLDER) if args.check else summary
            written = write_summary(collect_runs(source)[0], out)
            if args.check:
                problems += compare(summary, out, args.check_plots)
            else:
                removed = remove_stale(out, written)
                print(f"{summary}: {len(written)} files" + (f", removed {', '.join(removed)}" if removed else ""))
    for problem in problems:
        print(problem)
    if args.check:
        checked = len(folders) + (source in folders)
        print(f"{checked} reports checked: " + ("all up to date" if not problems else f"{len(problems)} problem(s)"))
    return 1 if problems else 0


if __name__ == "__main__":
    try:
        sys.exit(main(tyro.cli(Args)))
    except InputError as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(2)
