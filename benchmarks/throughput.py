"""Steady-state training throughput (env steps/s, one update per env step) of a training script.

Runs the real script for `--learning-starts + --steps` steps and reads the `charts/SPS` scalars it logs
every 100 steps, each the rate over the preceding 100 steps. Only intervals after the first
`--warmup` learning steps count. Prints the median and the spread.

    python benchmarks/throughput.py --script generate_experts.py --env-id Hopper-v5
    python benchmarks/throughput.py --script td3_sac_gail_adaptive.py --env-id Hopper-v5
"""

from __future__ import annotations

import glob
import os
import shlex
import subprocess
import sys
import tempfile
from dataclasses import dataclass

import numpy as np
import tyro

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@dataclass
class Args:
    script: str = "generate_experts.py"
    """the training script to measure"""
    env_id: str = "Hopper-v5"
    """the environment"""
    learning_starts: int = 2000
    """random steps before learning (not timed)"""
    steps: int = 8000
    """learning steps after learning_starts"""
    warmup: int = 1000
    """learning steps not counted"""
    torch_threads: int = 0
    """torch threads (0: torch's own)"""
    expert_path: str = ""
    """experts file for the GAIL scripts (default: experts/<env-id>.npz of this repo)"""
    extra: str = ""
    """more flags for the script, in one string, e.g. --extra="--disc-hidden-dim 64" """


def main(args: Args) -> None:
    work = tempfile.mkdtemp(prefix="throughput_")
    command = [sys.executable, os.path.join(ROOT, args.script), "--env-id", args.env_id,
               "--learning-starts", str(args.learning_starts), "--total-timesteps", str(args.learning_starts + args.steps),
               "--torch-threads", str(args.torch_threads), "--exp-name", "throughput", *shlex.split(args.extra)]  # fmt: skip
    if args.script == "generate_experts.py":
        command += ["--num-seeds", "1", "--rollout-episodes", "1", "--num-expert-episodes", "1", "--output-dir", work]
    else:
        command += ["--eval-episodes", "0"]
        command += ["--expert-path", os.path.abspath(args.expert_path or os.path.join(ROOT, "experts", f"{args.env_id}.npz"))]
    print(" ".join(command), flush=True)
    subprocess.run(command, cwd=work, check=True, stdout=subprocess.DEVNULL)

    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    event_files = glob.glob(os.path.join(work, "runs", "**", "events.out.tfevents.*"), recursive=True)
    accumulator = EventAccumulator(os.path.dirname(event_files[0]))
    accumulator.Reload()
    sps = np.array([e.value for e in accumulator.Scalars("charts/SPS") if e.step > args.learning_starts + args.warmup])
    print(f"{args.script} on {args.env_id}: {np.median(sps):.0f} env-steps/s median over {len(sps)} intervals of 100 steps "
          f"(min {sps.min():.0f}, max {sps.max():.0f})")  # fmt: skip


if __name__ == "__main__":
    main(tyro.cli(Args))
