"""The shipped-experts table of docs/experts.md, from experts/*.json, with the expert policy's own test
(experts/<env-id>/eval.json, written by `evaluate.py --checkpoint experts/<env-id>/model.pt`).

    python benchmarks/expert_table.py
"""

from __future__ import annotations

import glob
import json
import os

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main() -> None:
    import argparse

    argparse.ArgumentParser(description="Print the shipped-experts table of docs/experts.md (markdown), from experts/*.json.").parse_args()
    print("| set | R̄_e ± SD (selected episodes) | episodes | seeds | steps per seed | training wall time per seed | best seed's rollouts | expert policy's test: mean ± SD, P_E (the yardstick) |")
    print("|---|---|---|---|---|---|---|---|")
    for path in sorted(glob.glob(os.path.join(ROOT, "experts", "*.json"))):
        with open(path) as file:
            meta = json.load(file)
        per_seed = meta["per_seed"]
        steps = sorted({s["total_timesteps"] for s in per_seed})
        hours = [s["wall_time_s"] / 3600 for s in per_seed]
        best = next(s for s in per_seed if s["seed"] == meta["best_seed"])["rollout_returns"]
        best_mean = sum(best) / len(best)
        test = "-"
        test_path = os.path.join(os.path.splitext(path)[0], "eval.json")
        if os.path.exists(test_path):
            with open(test_path) as file:
                found = json.load(file)
            test = f"{found['mean_return']:.1f} ± {found['reward_sd']:.1f}, P_E {found['expert_surpassing_rate']:.0f} % ({found['episodes']} episodes)"
        print(f"| {os.path.basename(path)[: -len('.json')]} | {meta['expert_mean_return']:.1f} ± {meta['expert_return_sd']:.1f} | "
              f"{len(meta['selected_returns'])} | {len(per_seed)} ({', '.join(str(s) for s in meta['seeds'])}) | "
              f"{', '.join(f'{s:,}' for s in steps)} | {min(hours):.2f}–{max(hours):.2f} h | "
              f"seed {meta['best_seed']}: {best_mean:.1f} mean of {len(best)} | {test} |")  # fmt: skip


if __name__ == "__main__":
    main()
