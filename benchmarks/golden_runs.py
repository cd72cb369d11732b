"""Golden runs: three short, fixed-seed runs whose outputs a change that must not alter any value
(a restructuring, a speed-up) has to reproduce byte for byte.

    python benchmarks/golden_runs.py --out /tmp/golden                                    # run, print the hashes
    python benchmarks/golden_runs.py --out /tmp/golden --record benchmarks/golden.json    # keep them
    python benchmarks/golden_runs.py --out /tmp/golden2 --check benchmarks/golden.json    # compare, exit 1 on a change

Every flag that decides a value is given explicitly, so a later change of a default does not move
the comparison. The hashes are of episodes.csv, evals.csv and the test returns (the GAIL scripts),
and of the seed's episodes.csv and the experts arrays (generate_experts.py). They hold on one
machine type and thread count; another CPU may round differently.
"""

from __future__ import annotations

import glob
import hashlib
import json
import os
import subprocess
import sys
from dataclasses import dataclass
from typing import Optional

import numpy as np
import tyro

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from common.expert_data import EXPERT_KEYS  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BUDGET = ("--seed", "1", "--total-timesteps", "20000", "--torch-threads", "1", "--no-cuda")
GAIL = ("--eval-every", "10000", "--eval-every-episodes", "5", "--eval-episodes", "10", "--absorbing-states", "True",
        "--exploration-scale", "imitation")  # fmt: skip
RUNS = {
    "adaptive_hopper": ("td3_sac_gail_adaptive.py", "--env-id", "Hopper-v5", *BUDGET, *GAIL, "--controller", "gap",
                        "--reward-type", "gail"),  # fmt: skip
    "fixed_lunarlander": ("td3_sac_gail_fixed.py", "--env-id", "LunarLanderContinuous-v3", *BUDGET, *GAIL, "--reward-type", "airl"),
    "experts_hopper": ("generate_experts.py", "--env-id", "Hopper-v5", *BUDGET, "--num-seeds", "1", "--rollout-episodes", "3",
                       "--num-expert-episodes", "3", "--output-dir", "experts_out"),  # fmt: skip
}


@dataclass
class Args:
    out: str
    """a scratch folder for the runs (one sub-folder each)"""
    record: Optional[str] = None
    """write the hashes to this json"""
    check: Optional[str] = None
    """compare the hashes with this json; exit 1 when one differs"""
    only: tuple[str, ...] = ()
    """run only these (adaptive_hopper, fixed_lunarlander, experts_hopper); default: all"""


def sha256(path: str) -> str:
    with open(path, "rb") as file:
        return hashlib.sha256(file.read()).hexdigest()


def hashes_of(name: str, folder: str) -> dict[str, str]:
    if name.startswith("experts"):
        (seed_csv,) = glob.glob(os.path.join(folder, "runs", "experts", "*", "seed_1", "episodes.csv"))
        with np.load(glob.glob(os.path.join(folder, "experts_out", "*.npz"))[0]) as npz:
            arrays = hashlib.sha256(b"".join(npz[key].tobytes() for key in sorted(EXPERT_KEYS))).hexdigest()
        return {"episodes.csv": sha256(seed_csv), "experts arrays": arrays}
    (run_dir,) = glob.glob(os.path.join(folder, "runs", "*"))
    with open(os.path.join(run_dir, "eval.json")) as file:
        returns = json.load(file)["returns"]
    return {"episodes.csv": sha256(os.path.join(run_dir, "episodes.csv")), "evals.csv": sha256(os.path.join(run_dir, "evals.csv")),
            "test returns": hashlib.sha256(repr(returns).encode()).hexdigest()}  # fmt: skip


def main(args: Args) -> None:
    results = {}
    for name, (script, *flags) in RUNS.items():
        if args.only and name not in args.only:
            continue
        folder = os.path.join(args.out, name)
        if os.path.exists(folder):
            raise SystemExit(f"error: --out {args.out}: {folder} exists; give an empty folder")
        os.makedirs(folder)
        if script != "generate_experts.py":
            flags += ["--expert-path", os.path.join(ROOT, "experts", f"{flags[1]}.npz")]
        print(f"[{name}] python {script} {' '.join(flags)}", flush=True)
        with open(os.path.join(folder, "log.txt"), "w") as log:
            code = subprocess.run([sys.executable, os.path.join(ROOT, script), *flags], cwd=folder, stdout=log, stderr=subprocess.STDOUT).returncode
        if code != 0:
            raise SystemExit(f"error: {name} exited {code}; see {folder}/log.txt")
        results[name] = hashes_of(name, folder)
        for key, value in results[name].items():
            print(f"  {key}: {value}", flush=True)
    if args.record:
        with open(args.record, "w") as file:
            json.dump(results, file, indent=2)
            file.write("\n")
    if args.check:
        with open(args.check) as file:
            expected = json.load(file)
        changed = [f"{name} {key}" for name, values in expected.items() if name in results
                   for key, value in values.items() if results[name].get(key) != value]  # fmt: skip
        print("all golden outputs identical" if not changed else f"changed: {', '.join(changed)}")
        sys.exit(1 if changed else 0)


if __name__ == "__main__":
    main(tyro.cli(Args))
