"""Copy the small files of each *finished* run (the ones with an eval.json) from a sweep's working folder
into a results folder that is committed: config.json, episodes.csv, evals.csv and eval.json, never the
checkpoints, models, logs or event files. Unfinished runs are left where they are.

    python benchmarks/collect_results.py --source sweeps/imitation --dest results/imitation
"""

from __future__ import annotations

import glob
import os
import shutil
from dataclasses import dataclass

import tyro

SMALL_FILES = ("config.json", "episodes.csv", "evals.csv", "eval.json")


@dataclass
class Args:
    source: str
    """the sweep's working folder (benchmarks/sweep.py --results)"""
    dest: str
    """the committed results folder"""


def main(args: Args) -> None:
    if not os.path.isdir(args.source):
        raise SystemExit(f"error: --source {args.source}: not a folder")
    finished = sorted(os.path.dirname(p) for p in glob.glob(os.path.join(args.source, "**", "eval.json"), recursive=True))
    copied = 0
    for run_dir in finished:
        target = os.path.join(args.dest, os.path.relpath(run_dir, args.source))
        os.makedirs(target, exist_ok=True)
        for name in SMALL_FILES:
            if os.path.exists(os.path.join(run_dir, name)):
                shutil.copy2(os.path.join(run_dir, name), os.path.join(target, name))
        copied += 1
    print(f"{copied} finished runs copied from {args.source} to {args.dest}")


if __name__ == "__main__":
    main(tyro.cli(Args))
