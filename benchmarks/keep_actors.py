"""Keep a small copy of the actor from every checkpoint a run writes, for benchmarks/diagnose_actor.py.

A run keeps one checkpoint.pt, overwritten every --checkpoint-every steps. To see how its actor changed
(say, where the deterministic test collapsed), this watches the runs under a folder and saves each new
checkpoint's actor, args and step as <run>/actors/step_<N>.pt (a few hundred KB each).

    python benchmarks/keep_actors.py /work/sweeps/controllers --every 60
"""

from __future__ import annotations

import glob
import os
import time
from dataclasses import dataclass
from typing import Annotated

import torch
import tyro


@dataclass
class Args:
    folder: Annotated[str, tyro.conf.Positional]
    """the folder whose runs (any depth) are watched"""
    every: float = 60.0
    """seconds between looks"""
    once: bool = False
    """look once and exit"""


def keep(folder: str) -> int:
    """Save the actor of every checkpoint.pt under `folder` not kept yet; returns how many were saved."""
    saved = 0
    for path in glob.glob(os.path.join(folder, "**", "checkpoint.pt"), recursive=True):
        try:
            checkpoint = torch.load(path, map_location="cpu", weights_only=False)
        except Exception:  # being written (the write is atomic, but a look may race the rename): next time
            continue
        target = os.path.join(os.path.dirname(path), "actors", f"step_{checkpoint['global_step']}.pt")
        if not os.path.exists(target):
            os.makedirs(os.path.dirname(target), exist_ok=True)
            torch.save({key: checkpoint[key] for key in ("actor", "args", "global_step", "script", "exploration_weight") if key in checkpoint},
                       target + ".tmp")
            os.replace(target + ".tmp", target)
            saved += 1
    return saved


def main(args: Args) -> None:
    while True:
        count = keep(args.folder)
        if count:
            print(f"{time.strftime('%H:%M:%S')}: kept {count} actor(s)", flush=True)
        if args.once:
            return
        time.sleep(args.every)


if __name__ == "__main__":
    main(tyro.cli(Args))
