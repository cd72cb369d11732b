"""Copy the small files of each *finished* run (the ones with an eval.json) from a sweep's working folder
into a results folder that is committed: config.json, episodes.csv, evals.csv and eval.json, never the
checkpoints, models, logs or event files. Unfinished runs are left where they are. A finished run is
copied again on every call, so the sweep's copy wins; a destination file that differed (one re-evaluated
in the results folder only, say) is named as replaced, so that `git diff` can bring it back.

An adaptive run's controller trace (the `adapt/*` scalars: g^_t, g_t, the imitation gap and w, one row per
controller update) is read from its tensorboard event files, which are too large to commit, and written
as a small controller.csv beside the others; `evaluate.py report` plots the gap from it.

    python benchmarks/collect_results.py --source sweeps/imitation --dest results/imitation
"""

from __future__ import annotations

import csv
import filecmp
import glob
import os
import shutil
from dataclasses import dataclass

import tyro

SMALL_FILES = ("config.json", "episodes.csv", "evals.csv", "eval.json")
CONTROLLER_TAGS = {"adapt/progress": "progress", "adapt/signal": "signal", "adapt/gap": "imitation_gap",
                   "adapt/exploration_weight": "exploration_weight"}  # fmt: skip


@dataclass
class Args:
    source: str
    """the sweep's working folder (benchmarks/sweep.py --results)"""
    dest: str
    """the committed results folder"""


def controller_trace(run_dir: str) -> list[dict]:
    """The controller's scalars from a run's event files, one row per step, in step order. A resumed run has
    one file per segment (named by its start time); where segments overlap, the later one is kept."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    rows: dict[int, dict] = {}
    for path in sorted(glob.glob(os.path.join(run_dir, "events.out.tfevents.*"))):
        events = EventAccumulator(path, size_guidance={"scalars": 0})
        events.Reload()
        for tag in set(CONTROLLER_TAGS) & set(events.Tags()["scalars"]):
            for event in events.Scalars(tag):
                rows.setdefault(event.step, {"global_step": event.step})[CONTROLLER_TAGS[tag]] = event.value
    return [rows[step] for step in sorted(rows) if len(rows[step]) == len(CONTROLLER_TAGS) + 1]


def write_controller_csv(rows: list[dict], path: str) -> None:
    with open(path, "w", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=["global_step", *CONTROLLER_TAGS.values()], lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)


def main(args: Args) -> None:
    if not os.path.isdir(args.source):
        raise SystemExit(f"error: --source {args.source}: not a folder")
    finished = sorted(os.path.dirname(p) for p in glob.glob(os.path.join(args.source, "**", "eval.json"), recursive=True))
    replaced = []
    for run_dir in finished:
        target = os.path.join(args.dest, os.path.relpath(run_dir, args.source))
        os.makedirs(target, exist_ok=True)
        for name in SMALL_FILES:
            source, destination = os.path.join(run_dir, name), os.path.join(target, name)
            if os.path.exists(source):
                if os.path.exists(destination) and not filecmp.cmp(source, destination, shallow=False):
                    replaced.append(destination)
                shutil.copy2(source, destination)
        trace = controller_trace(run_dir)
        if trace:
            write_controller_csv(trace, os.path.join(target, "controller.csv"))
    print(f"{len(finished)} finished runs copied from {args.source} to {args.dest}")
    for path in replaced:
        print(f"replaced, it differed from the sweep's copy: {path}")


if __name__ == "__main__":
    main(tyro.cli(Args))
