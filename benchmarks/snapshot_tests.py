"""Periodic tests for runs of scripts that have no --eval-every (an older commit's, for its defaults): the
actor is copied out of a run's checkpoint.pt as the run passes each multiple of --every steps, and the
copies are tested afterwards under today's test protocol, into the evals.csv that --eval-every writes.

    python benchmarks/snapshot_tests.py --source sweeps/table2/Hopper-v5/adaptive_old_defaults --follow &  # beside the sweep
    python benchmarks/snapshot_tests.py --source sweeps/table2/Hopper-v5/adaptive_old_defaults --test      # once it is done

The runs must save checkpoints often (`--checkpoint-every 1000`): a copy comes from the first checkpoint
at or past each multiple, and evals.csv names both the multiple (`checkpoint`, the row of the report's
periodic table) and the step the copy was made at (`global_step`), as PPO-GAIL's tests are reported.
--follow polls until it is stopped (Ctrl-C); a copy it missed (a multiple passed while it was not
running) is named when --test runs, and stays missing.
"""

from __future__ import annotations

import csv
import glob
import json
import math
import os
import sys
import time
from dataclasses import dataclass

import torch
import tyro

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from common.experiment import EVALS_HEADER  # noqa: E402
from common.expert_data import load_expert_mean_return, load_random_return  # noqa: E402
from common.files import InputError, fail  # noqa: E402
import evaluate  # noqa: E402

COLUMNS = ["checkpoint", *EVALS_HEADER]  # --eval-every's evals.csv, and the multiple each copy belongs to


@dataclass
class Args:
    source: list[str]
    """folders of runs (a sweep's job folders); every folder under them with a config.json is a run"""
    every: int = 50_000
    """the interval of the copies, in env steps (the other scripts' --eval-every)"""
    follow: bool = False
    """keep copying actors out of the runs' checkpoints as they pass each multiple, until stopped"""
    test: bool = False
    """test every copy and write each run's evals.csv"""
    episodes: int = 20
    """deterministic test episodes per copy (the other scripts' --eval-every-episodes)"""
    experts_dir: str = "experts"
    """where <env-id>.json is, whose R_e the tests are scored against"""
    poll: float = 5.0
    """seconds between two looks at the runs with --follow"""


def run_dirs(sources: list[str]) -> list[str]:
    return sorted({os.path.dirname(path) for source in sources for path in glob.glob(os.path.join(source, "**", "config.json"), recursive=True)})


def last_step(run_dir: str) -> int:
    """The step of the newest training episode in episodes.csv; 0 before the first."""
    try:
        with open(os.path.join(run_dir, "episodes.csv"), newline="") as file:
            rows = list(csv.DictReader(file))
        return int(rows[-1]["global_step"]) if rows else 0
    except (OSError, KeyError, ValueError, csv.Error):
        return 0


def taken(run_dir: str) -> dict[int, str]:
    """multiple -> the copy of the actor made for it"""
    paths = glob.glob(os.path.join(run_dir, "snapshots", "step_*.pt"))
    return {int(os.path.basename(path)[len("step_") : -len(".pt")]): path for path in paths}


def take_snapshot(run_dir: str, every: int) -> str | None:
    """Copy the actor out of the run's checkpoint.pt if that checkpoint is the first one at or past a
    multiple of `every` that has no copy yet. Returns the copy's path, or None; a checkpoint that is not a
    GAIL script's (no actor) is an InputError, which --follow names once and then skips that run."""
    have = taken(run_dir)
    if not any(multiple not in have for multiple in range(every, last_step(run_dir) + 1, every)):
        return None  # cheap: the checkpoint is read only once the run has passed a multiple without a copy
    path = os.path.join(run_dir, "checkpoint.pt")
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=False)
    except (OSError, EOFError, RuntimeError, ValueError):
        return None  # not written yet, or mid-replace: the next look tries again
    missing = [key for key in ("global_step", "actor", "args") if key not in checkpoint] if isinstance(checkpoint, dict) else ["dict"]
    if missing:
        raise InputError(f"{path}: not a GAIL script's checkpoint (no {', '.join(missing)})")
    step = int(checkpoint["global_step"])
    snapshot = {key: checkpoint[key] for key in ("actor", "args", "exploration_weight", "activation", "action_output") if key in checkpoint}
    multiple = step - step % every
    if multiple < every or multiple in have:
        return None
    path = os.path.join(run_dir, "snapshots", f"step_{multiple}.pt")
    os.makedirs(os.path.dirname(path), exist_ok=True)
    torch.save({**snapshot, "global_step": step}, path + ".tmp")
    os.replace(path + ".tmp", path)
    return path


def follow(args: Args) -> None:
    print(f"copying the actors of the runs under {' '.join(args.source)} at each multiple of {args.every} steps; Ctrl-C stops", flush=True)
    refused: set[str] = set()
    while True:
        for run_dir in sorted(set(run_dirs(args.source)) - refused):
            try:
                path = take_snapshot(run_dir, args.every)
            except InputError as error:
                refused.add(run_dir)  # named once, then left alone
                print(f"error: {error}; its run is skipped", flush=True)
                continue
            if path:
                print(f"{time.strftime('%H:%M:%S')} {path}", flush=True)
        time.sleep(args.poll)


def test_snapshots(run_dir: str, args: Args) -> list[dict]:
    """Test each copy of the run's actor under the test protocol, as --eval-every would have at its step,
    and write evals.csv. Refuses to replace an evals.csv that --eval-every wrote."""
    evals_path = os.path.join(run_dir, "evals.csv")
    if os.path.exists(evals_path):
        with open(evals_path, newline="") as file:
            header = next(csv.reader(file), [])
        if "checkpoint" not in header:
            raise InputError(f"{evals_path}: written by the run's own --eval-every tests; not replaced")
    with open(os.path.join(run_dir, "config.json")) as file:
        config = json.load(file)
    env_id, seed = config["env_id"], int(config["seed"])
    env = evaluate.make_checked_env(env_id)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    env.close()
    expert_mean_return = load_expert_mean_return(os.path.join(args.experts_dir, f"{env_id}.json"), env_id, obs_dim, act_dim)
    random_return = load_random_return(os.path.join(args.experts_dir, f"{env_id}.json"))
    have = taken(run_dir)
    missing = [m for m in range(args.every, max(have, default=0), args.every) if m not in have]
    if missing:
        print(f"{run_dir}: no copy for {', '.join(map(str, missing))} (passed while --follow was not running)", flush=True)
    rows = []
    for multiple, path in sorted(have.items()):
        snapshot = torch.load(path, map_location="cpu", weights_only=False)
        policy = evaluate.deterministic_policy(snapshot["actor"], activation=snapshot.get("activation", "relu"),
                                               action_output=snapshot.get("action_output", "tanh"))  # fmt: skip
        with torch.no_grad():
            test = evaluate.test_report(evaluate.run_test_episodes(policy, env_id, seed, args.episodes), expert_mean_return, random_return)
        weight = snapshot.get("exploration_weight")
        rows.append({"checkpoint": multiple, "global_step": snapshot["global_step"], **{key: test[key] for key in COLUMNS[2:-1]},
                     "exploration_weight": float(weight) if weight is not None else math.nan})  # fmt: skip
        print(f"{run_dir} step {snapshot['global_step']}: {evaluate.format_report(test)}", flush=True)
    if rows:
        with open(evals_path + ".tmp", "w", newline="") as file:
            writer = csv.DictWriter(file, fieldnames=COLUMNS, lineterminator="\n")
            writer.writeheader()
            writer.writerows(rows)
        os.replace(evals_path + ".tmp", evals_path)
    return rows


def main(args: Args) -> None:
    if args.every < 1 or args.episodes < 1 or not (args.follow or args.test):
        raise InputError("give --follow or --test, with --every >= 1 and --episodes >= 1")
    for source in args.source:
        if not (args.follow or os.path.isdir(source)):  # --follow may start before the sweep makes its folders
            raise InputError(f"--source {source}: not a folder")
    if args.follow:
        try:
            follow(args)
        except KeyboardInterrupt:
            print("stopped", flush=True)
    if args.test:
        for run_dir in run_dirs(args.source):
            if taken(run_dir):
                test_snapshots(run_dir, args)


if __name__ == "__main__":
    try:
        main(tyro.cli(Args))
    except InputError as error:
        fail(str(error))
