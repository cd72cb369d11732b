"""Resident memory (RSS) of a training run against its env step: is it flat once the replay buffer is full?

Starts the script, reads its progress lines (`step N | ...`, at least every 10 s) and samples the process's
VmRSS from /proc at each one. Prints RSS at the requested steps and writes every sample to a CSV.

    python benchmarks/memory.py --script td3_sac_gail_adaptive.py --env-id Hopper-v5 --total-timesteps 200000 --buffer-size 50000
"""

from __future__ import annotations

import csv
import os
import re
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field

import tyro

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
STEP = re.compile(r"step (\d+)")


@dataclass
class Args:
    script: str = "td3_sac_gail_adaptive.py"
    """the GAIL script to measure"""
    env_id: str = "Hopper-v5"
    """the environment"""
    total_timesteps: int = 200_000
    """length of the run"""
    buffer_size: int = 50_000
    """replay buffer capacity: RSS should stop growing once it is full"""
    report_at: list[int] = field(default_factory=lambda: [50_000, 100_000, 200_000])
    """steps at which to print RSS (the nearest sample at or after each)"""
    torch_threads: int = 1
    """torch threads of the run"""
    out: str = "memory.csv"
    """every (step, RSS) sample"""


def rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as file:
        for line in file:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS")


def main(args: Args) -> None:
    work = tempfile.mkdtemp(prefix="memory_")
    command = [sys.executable, "-u", os.path.join(ROOT, args.script), "--env-id", args.env_id,
               "--total-timesteps", str(args.total_timesteps), "--buffer-size", str(args.buffer_size),
               "--torch-threads", str(args.torch_threads), "--eval-episodes", "0", "--exp-name", "memory",
               "--expert-path", os.path.join(ROOT, "experts", f"{args.env_id}.npz")]  # fmt: skip
    process = subprocess.Popen(command, cwd=work, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    samples = []
    for line in process.stdout:
        match = STEP.match(line)
        if match and process.poll() is None:
            samples.append((int(match.group(1)), rss_mb(process.pid)))
            print(f"step {samples[-1][0]}: RSS {samples[-1][1]:.0f} MB", flush=True)
    if process.wait() != 0:
        raise SystemExit(f"error: {args.script} exited with {process.returncode}")
    with open(args.out, "w", newline="") as file:
        csv.writer(file).writerows([["global_step", "rss_mb"], *samples])
    for target in args.report_at:
        later = [(step, rss) for step, rss in samples if step >= target]
        if later:
            print(f"RSS at step {later[0][0]} (>= {target}): {later[0][1]:.0f} MB")
    print(f"{len(samples)} samples in {args.out}")


if __name__ == "__main__":
    main(tyro.cli(Args))
