"""`python evaluate.py report`: the paper's tables and plots from a folder of runs, mu +- sigma over seeds.

Everything is recomputed from the runs' raw files (config.json, episodes.csv, evals.csv, eval.json, and an
adaptive run's controller.csv from benchmarks/collect_results.py), so the report regenerates from committed
results. R_random, the floor of the normalised return, comes from the experts json of each env.
`write_summary` draws Table II across its envs: the headline figure and rliable's aggregate."""

from __future__ import annotations

import csv
import glob
import json
import math
import os
import re
import textwrap
import zlib
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from common.expert_data import load_random_return
from common.files import InputError
from common.metrics import (convergence_episode, first_step_at, mean_and_sd, normalized_return, return_at_score,
                            test_report)

EXPERTS_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "experts")


@dataclass
class ReportArgs:
    runs: str
    """a folder holding runs (a sweep's results folder, or any folder with runs/<run_name>/ inside)"""
    out: str
    """where the tables (markdown and CSV) and the plots (PNG) go"""
    window: int = 20
    """W for the convergence episode and the smoothing of the training curves"""
    experts_dir: str = EXPERTS_DIR
    """where each env's R_random is read: <experts-dir>/<env-id>.json's random_return (generate_experts.py
    records it: the mean return of uniform random actions under the test protocol)"""


NORMALISED_RETURN = ("The normalised return is D4RL's score (R − R_random) / (R̄_e − R_random): 0 for uniform "
                     "random actions, 1 for the expert data's mean return R̄_e, with R the mean test return and "
                     "R_random the mean return of uniform random actions under the same test protocol (100 episodes "
                     "of the test seed stream)")


# ---------------------------------------------------------------------------------------------------
# Reading the runs
# ---------------------------------------------------------------------------------------------------


def _number(value) -> Optional[float]:
    """value where it is a finite int or float (not a bool), else None."""
    is_number = isinstance(value, (int, float)) and not isinstance(value, bool)
    return float(value) if is_number and math.isfinite(value) else None


def read_run(run_dir: str) -> dict:
    """A run's config, training episodes and test returns. Raises InputError saying what is missing."""
    config = _read_config(run_dir)
    steps, returns, weights = _read_episodes(run_dir)
    report = _read_eval(run_dir)
    test_returns, expert_mean = report["test_returns"], report["expert_mean_return"]
    if not all(math.isfinite(value) for value in [*returns, *test_returns, expert_mean]):
        raise InputError(f"{run_dir}: holds a NaN or inf return (in episodes.csv or eval.json)")
    eval_every = config.get("eval_every")  # a test at step t belongs to checkpoint t - t % eval_every
    is_interval = isinstance(eval_every, int) and not isinstance(eval_every, bool) and eval_every > 0
    eval_every = eval_every if is_interval else None
    evals_path = os.path.join(run_dir, "evals.csv")
    eval_steps, eval_returns = _read_series(evals_path, "mean_return")  # --eval-every's tests
    gap_steps, gaps = _read_series(os.path.join(run_dir, "controller.csv"), "imitation_gap")  # an adaptive run's trace
    return {"dir": run_dir, "env_id": config["env_id"], "config": config["exp_name"], "seed": int(config["seed"]),
            "alpha": _number(config.get("alpha")), "eval_every": eval_every,
            "adaptive": "adaptation_rate" in config,  # the adaptive script's controller moves w; the others hold it
            "steps": steps, "returns": returns, "weights": weights, **report,
            "eval_steps": eval_steps, "eval_returns": eval_returns,
            "eval_checkpoints": _read_checkpoints(evals_path, eval_steps, eval_every),
            "gap_steps": gap_steps, "gaps": gaps,
            "gap_threshold": _number(config.get("gap_threshold")) if config.get("controller") == "gap" else None}


def _read_config(run_dir: str) -> dict:
    try:
        with open(os.path.join(run_dir, "config.json")) as file:
            config = json.load(file)
        int(config["seed"])
        if not (isinstance(config["env_id"], str) and isinstance(config["exp_name"], str)):
            raise TypeError("env_id and exp_name must be strings")
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as error:
        raise InputError(f"{run_dir}: unreadable config.json ({type(error).__name__}: {error})") from None
    return config


def _read_episodes(run_dir: str) -> tuple[list[int], list[float], list[float]]:
    try:
        with open(os.path.join(run_dir, "episodes.csv"), newline="") as file:
            rows = list(csv.DictReader(file))
        steps = [int(row["global_step"]) for row in rows]
        returns = [float(row["return"]) for row in rows]
        weights = [float(row["exploration_weight"]) for row in rows]
    except (OSError, ValueError, KeyError, TypeError, csv.Error) as error:
        raise InputError(f"{run_dir}: unreadable episodes.csv ({type(error).__name__}: {error})") from None
    return steps, returns, weights


def _read_eval(run_dir: str) -> dict:
    """The final test's returns and R_e, the expert policy's own test (the yardstick row; optional) and the
    training wall time (where the script records it)."""
    eval_path = os.path.join(run_dir, "eval.json")
    if not os.path.exists(eval_path):
        raise InputError(f"{run_dir}: no eval.json (unfinished, or run with --eval-episodes 0)")
    try:
        with open(eval_path) as file:
            report = json.load(file)
        test_returns, expert_mean = [float(r) for r in report["returns"]], float(report["expert_mean_return"])
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise InputError(f"{eval_path}: unreadable ({type(error).__name__}: {error})") from None
    if not test_returns:
        raise InputError(f"{eval_path}: holds no test returns")
    expert_policy = report.get("expert_policy")
    try:
        expert_policy_returns = [float(r) for r in expert_policy["returns"]] if isinstance(expert_policy, dict) else []
    except (KeyError, TypeError, ValueError):
        expert_policy_returns = []
    return {"test_returns": test_returns, "expert_mean_return": expert_mean,
            "train_time_s": _number(report.get("train_time_s")),
            "expert_policy_returns": [r for r in expert_policy_returns if math.isfinite(r)]}


def _read_series(path: str, column: str) -> tuple[list[int], list[float]]:
    """global_step and one column of an optional per-step CSV of a run; empty where the file is absent."""
    if not os.path.exists(path):
        return [], []
    try:
        with open(path, newline="") as file:
            rows = list(csv.DictReader(file))
        return [int(row["global_step"]) for row in rows], [float(row[column]) for row in rows]
    except (OSError, ValueError, KeyError, TypeError, csv.Error) as error:
        raise InputError(f"{path}: unreadable ({type(error).__name__}: {error})") from None


def _read_checkpoints(path: str, steps: list[int], eval_every: int | None) -> list[int]:
    """The checkpoint each periodic test belongs to: the multiple of eval_every at or below its step, or,
    where evals.csv names it in a `checkpoint` column (benchmarks/snapshot_tests.py, for runs of scripts
    without --eval-every), that."""
    if steps:
        with open(path, newline="") as file:
            rows = list(csv.DictReader(file))
        if rows and "checkpoint" in rows[0]:
            try:
                return [int(row["checkpoint"]) for row in rows]
            except (ValueError, TypeError) as error:
                raise InputError(f"{path}: unreadable checkpoint column ({type(error).__name__}: {error})") from None
    return [step - step % (eval_every or 1) for step in steps]


def random_return_of(env_id: str, experts_dir: str) -> float:
    """R_random of env_id: <experts_dir>/<env_id>.json's random_return. Raises InputError where it is missing."""
    path = os.path.join(experts_dir, f"{env_id}.json")
    if not os.path.exists(path):
        raise InputError(f"{path}: not found; the normalised return needs {env_id}'s R_random from it (--experts-dir)")
    value = load_random_return(path)
    if value is None:
        raise InputError(f"{path} records no random_return (R_random, which generate_experts.py measures with "
                         f"evaluate.random_policy_return); the normalised return needs it")  # fmt: skip
    return value


def collect_runs(root: str, experts_dir: str = EXPERTS_DIR) -> tuple[list[dict], list[str]]:
    """Every run under `root` (a folder with config.json), its env's R_random added as random_return and its
    normalised return as score, and one line per run that was skipped."""
    if not os.path.isdir(root):
        raise InputError(f"--runs {root}: not a folder")
    configs = glob.glob(os.path.join(root, "**", "config.json"), recursive=True)
    run_dirs = sorted(os.path.dirname(path) for path in configs)
    run_dirs = [d for d in run_dirs if os.path.exists(os.path.join(d, "episodes.csv"))]
    if not run_dirs:
        raise InputError(f"--runs {root}: no runs found (a run is a folder with config.json and episodes.csv)")
    runs, skipped, floors = [], [], {}
    for run_dir in run_dirs:
        try:
            run = read_run(run_dir)
            if run["env_id"] not in floors:
                floors[run["env_id"]] = random_return_of(run["env_id"], experts_dir)
        except InputError as error:
            skipped.append(str(error))
            continue
        run["random_return"] = floors[run["env_id"]]
        run["score"] = normalized_return(np.mean(run["test_returns"]), run["expert_mean_return"], run["random_return"])
        runs.append(run)
    if not runs:
        raise InputError(f"--runs {root}: none of the {len(run_dirs)} runs can be reported: {skipped[0]}")
    return runs, skipped


# ---------------------------------------------------------------------------------------------------
# Configurations: their order and their colours, the same in every report
# ---------------------------------------------------------------------------------------------------

_NUMBER = re.compile(r"(\d+(?:\.\d+)?(?:e[-+]?\d+)?)")


# The paper's configurations, in the order of its Table II (the baselines, then the method) with Table III's
# two extra rows where that table has them: the report's columns and rows read in this order.
PAPER_ORDER = ("ppo_gail", "td3_gail", "sac_gail", "plain", "fixed", "adaptive_unbounded", "adaptive")


def config_order(name: str) -> tuple:
    """A sort key: the paper's configurations first, in PAPER_ORDER; then any other name, reading its numbers
    as numbers, so that alpha_1e-4, alpha_5e-4, alpha_5e-3 and alpha_1e-2 come in the order of their values,
    not of their spelling."""
    rank = PAPER_ORDER.index(name) if name in PAPER_ORDER else len(PAPER_ORDER)
    parts = _NUMBER.split(name)
    return (rank, *((1, float(part), "") if index % 2 else (0, 0.0, part) for index, part in enumerate(parts) if part))


# One colour per configuration name, the same in every report: the paper's configurations, then the other
# configurations of the committed results (names that share a colour never share a report).
CONFIG_COLORS = {"ppo_gail": "#9467bd", "td3_gail": "#ff7f0e", "sac_gail": "#2ca02c", "plain": "#8c564b",
                 "fixed": "#1f77b4", "adaptive_unbounded": "#e377c2", "adaptive": "#d62728",
                 "adaptive_old_defaults": "#17becf",
                 "alpha_1e-4": "#1b9e77", "alpha_5e-4": "#66a61e", "alpha_5e-3": "#e6ab02", "alpha_1e-2": "#a6761d",
                 "paper": "#393b79", "paper_no_absorbing": "#17becf", "paper_no_absorbing_unit_scale": "#bcbd22",
                 "paper_unit_scale": "#7570b3",
                 "ppo_gail_gail_running": "#1b9e77", "ppo_gail_gail_running_8envs": "#66a61e",
                 "ppo_gail_running": "#e6ab02",
                 "ppo_gail_disc32": "#393b79", "ppo_gail_disc32_nogp": "#17becf", "ppo_gail_disc5": "#bcbd22",
                 "ppo_gail_nogp": "#b15928", "ppo_gail_quickstart": "#843c39", "adaptive_paper": "#393b79",
                 "gail_absorbing": "#1f77b4", "airl_absorbing": "#e6ab02", "airl_plain": "#d62728",
                 "val_gap_wmax02": "#e377c2", "val_paper_wmax02": "#393b79",
                 "scarce_plain": "#c49c94", "scarce_fixed": "#aec7e8", "scarce_adaptive": "#ff9896",
                 "scarce_adaptive_paper": "#9c9ede"}  # fmt: skip
# the validation and medium-expert runs of a method in the method's colour (the scarce ones lighter, above)
MEDIUM_METHODS = ("plain", "fixed", "adaptive", "adaptive_paper", "sac_gail")
CONFIG_COLORS.update({f"{kind}_{method}": CONFIG_COLORS[method]
                      for kind, methods in (("val", ("plain", "fixed")), ("medium", MEDIUM_METHODS)) for method in methods})
CONFIG_COLORS["val_gap"] = CONFIG_COLORS["adaptive"]
# any other name: the colour of these its name hashes to (none is the gray or black of the reference lines)
OTHER_COLORS = ("#17becf", "#bcbd22", "#1b9e77", "#393b79", "#66a61e", "#e6ab02", "#a6761d", "#7570b3",
                "#b15928", "#637939", "#843c39", "#7b4173", "#8c6d31", "#5254a3")  # fmt: skip


def config_colors(names: list[str]) -> dict[str, str]:
    """A colour per configuration: CONFIG_COLORS's where it has the name; for any other name the one of
    OTHER_COLORS its name hashes to, or, where a configuration of the same report has that colour already,
    the next free one (the names taken in config_order)."""
    colors = {name: CONFIG_COLORS[name] for name in names if name in CONFIG_COLORS}
    for name in sorted((n for n in names if n not in CONFIG_COLORS), key=config_order):
        index, taken = zlib.crc32(name.encode()), set(colors.values())
        free = [OTHER_COLORS[(index + step) % len(OTHER_COLORS)] for step in range(len(OTHER_COLORS))]
        colors[name] = next((color for color in free if color not in taken), free[0])
    return colors


def _by_env_and_config(groups: dict) -> list:
    return sorted(groups.items(), key=lambda item: (item[0][0], config_order(item[0][1])))


def _groups(runs: list[dict]) -> dict[tuple[str, str], list[dict]]:
    groups: dict[tuple[str, str], list[dict]] = {}
    for run in runs:
        groups.setdefault((run["env_id"], run["config"]), []).append(run)
    return groups


# ---------------------------------------------------------------------------------------------------
# Tables
# ---------------------------------------------------------------------------------------------------

TEST_METRICS = ("mean_return", "expert_surpassing_rate", "normalized_return", "reward_sd")
EXPERT_POLICY_ROW = "expert policy"


def metrics_over(tests: list[tuple[list[float], float]], random_return: float) -> dict:
    """mu and sigma (as key and key_sd) of each of test_report's metrics over tests, each (returns, R_e); None
    for the normalised return where some R_e is not above R_random (it has no scale there)."""
    reports = [test_report(returns, expert_mean, random_return) for returns, expert_mean in tests]
    row = {}
    for key in TEST_METRICS:
        values = [report[key] for report in reports]
        row[key], row[f"{key}_sd"] = mean_and_sd(values) if all(math.isfinite(v) for v in values) else (None, None)
    return row


def summarize(runs: list[dict], window: int) -> list[dict]:
    """One row per (env, configuration): mu and sigma over seeds, recomputed from the raw returns."""
    rows = []
    for (env_id, name), group in _by_env_and_config(_groups(runs)):
        converged = [c for c in (convergence_episode(r["returns"], window) for r in group) if c is not None]
        row = {"env_id": env_id, "config": name, "n": len(group), "seeds": sorted(r["seed"] for r in group),
               "alpha": group[0]["alpha"], "expert_mean_return": group[0]["expert_mean_return"],
               "random_return": group[0]["random_return"]}  # fmt: skip
        row.update(metrics_over([(r["test_returns"], r["expert_mean_return"]) for r in group], row["random_return"]))
        convergence = mean_and_sd(converged) if converged else (None, None)
        row["convergence_episode"], row["convergence_episode_sd"] = convergence
        row["n_converged"] = len(converged)
        times = [r["train_time_s"] for r in group if r["train_time_s"] is not None]
        row["train_time_s"], row["train_time_s_sd"] = mean_and_sd(times) if len(times) == len(group) else (None, None)
        rows.append(row)
    for env_id in sorted({run["env_id"] for run in runs}):
        row = _expert_policy_row(env_id, [r for r in runs if r["env_id"] == env_id])
        if row is not None:
            rows.append(row)
    return rows


def _expert_policy_row(env_id: str, runs: list[dict]) -> Optional[dict]:
    """The yardstick: the expert policy's own test. Runs copy the test that sat beside the experts file when
    they ended, so a folder of runs made before and after that test was redone holds two: each distinct
    test is one sample of the row."""
    tests = {tuple(r["expert_policy_returns"]): r["expert_mean_return"] for r in runs if r["expert_policy_returns"]}
    if not tests:
        return None
    row = {"env_id": env_id, "config": EXPERT_POLICY_ROW, "n": len(tests), "seeds": [], "alpha": None,
           "expert_mean_return": next(iter(tests.values())), "random_return": runs[0]["random_return"],
           "convergence_episode": None, "convergence_episode_sd": None, "n_converged": 0, "train_time_s": None,
           "train_time_s_sd": None}  # fmt: skip
    row.update(metrics_over(list(tests.items()), row["random_return"]))
    return row


def _pm(mean, sd, digits=1) -> str:
    return "-" if mean is None else f"{mean:.{digits}f} ± {sd:.{digits}f}"


def _percent(score: Optional[float]) -> str:
    return "-" if score is None or not math.isfinite(score) else f"{100 * score:.1f} %"


SUMMARY_COLUMNS = ["env_id", "config", "n", "mean_return", "mean_return_sd", "expert_surpassing_rate",
                   "expert_surpassing_rate_sd", "normalized_return", "normalized_return_sd", "reward_sd",
                   "reward_sd_sd", "convergence_episode", "convergence_episode_sd", "n_converged",
                   "expert_mean_return", "random_return", "train_time_s", "train_time_s_sd"]


def write_tables(rows: list[dict], out: str) -> list[str]:
    """summary.md/.csv (Table III's columns for every env and configuration) and Table II's two pivots."""
    with open(os.path.join(out, "summary.csv"), "w", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=SUMMARY_COLUMNS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    lines = ["| env | configuration | n | mean test reward | P_E (%) | normalised return | reward SD "
             "| convergence episode | train time (s) |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        cells = [r["env_id"], r["config"], r["n"], _pm(r["mean_return"], r["mean_return_sd"]),
                 _pm(r["expert_surpassing_rate"], r["expert_surpassing_rate_sd"]),
                 _pm(r["normalized_return"], r["normalized_return_sd"], 3), _pm(r["reward_sd"], r["reward_sd_sd"]),
                 _pm(r["convergence_episode"], r["convergence_episode_sd"], 0) + f" ({r['n_converged']}/{r['n']})",
                 _pm(r["train_time_s"], r["train_time_s_sd"], 0)]  # fmt: skip
        lines.append("| " + " | ".join(str(cell) for cell in cells) + " |")
    floors = {r["env_id"]: r["random_return"] for r in rows}
    note = (f"{NORMALISED_RETURN}; here R_random = "
            + ", ".join(f"{value:.1f} ({env_id})" for env_id, value in sorted(floors.items())) + ".")
    written = _write_markdown(out, "summary.md", "Test results, μ ± σ over seeds (Table III's columns)", lines, note)
    def surpassing(r):
        return f"{_pm(r['expert_surpassing_rate'], r['expert_surpassing_rate_sd'])} (n={r['n']})"

    def test_return(r):
        return f"{_pm(r['mean_return'], r['mean_return_sd'])} ({_percent(r['normalized_return'])}, n={r['n']})"

    written += _write_pivot(rows, out, "table2_expert_surpassing",
                            "Expert-surpassing rate P_E (%), μ ± σ over seeds (Table II)", surpassing,
                            {"P_E": "expert_surpassing_rate", "P_E_sd": "expert_surpassing_rate_sd"})  # fmt: skip
    written += _write_pivot(rows, out, "table2_test_return", "Mean test reward, μ ± σ over seeds, and the normalised "
                            "return in % (as in summary.md; Table II)", test_return,
                            {key: key for key in ("mean_return", "mean_return_sd", "normalized_return",
                                                  "normalized_return_sd")})  # fmt: skip
    return written + ["summary.csv"]


def config_columns(rows: list[dict]) -> list[str]:
    """Every configuration in rows, in config_order, the expert policy's row last."""
    return sorted({r["config"] for r in rows}, key=lambda name: (name == EXPERT_POLICY_ROW, config_order(name)))


def _write_pivot(rows: list[dict], out: str, name: str, title: str, cell_text, csv_keys: dict[str, str]) -> list[str]:
    """name.md (a row per env, a column per configuration, cell_text(row) in each cell, "-" where an env
    lacks that configuration) and name.csv (for each configuration, the csv_keys columns and n)."""
    envs, configs = sorted({r["env_id"] for r in rows}), config_columns(rows)
    cell = {(r["env_id"], r["config"]): r for r in rows}
    lines = ["| env | " + " | ".join(configs) + " |", "|---|" + "---|" * len(configs)]
    csv_rows = [["env_id", *[f"{c}_{k}" for c in configs for k in (*csv_keys, "n")]]]
    for env_id in envs:
        found = [cell.get((env_id, c)) for c in configs]
        lines.append(f"| {env_id} | " + " | ".join("-" if r is None else cell_text(r) for r in found) + " |")
        values = [[None] * len(csv_keys) + [0] if r is None else [r[k] for k in csv_keys.values()] + [r["n"]]
                  for r in found]  # fmt: skip
        csv_rows.append([env_id, *[v for group in values for v in group]])
    with open(os.path.join(out, f"{name}.csv"), "w", newline="") as file:
        csv.writer(file).writerows(csv_rows)
    return _write_markdown(out, f"{name}.md", title, lines) + [f"{name}.csv"]


TIME_TO_EXPERT_SCORE = 0.9  # the normalised return at which a training curve counts as at the expert


def write_time_to_expert(runs: list[dict], out: str, window: int) -> list[str]:
    """time_to_expert.md/.csv: per env and configuration, the env steps at which the training curve (the
    trailing mean of W returns) first reaches normalised return 0.9, mu +- sigma over the seeds that reach
    it, and the wall time there where the run records its training time (steps there / all steps x train
    time, so at the run's average speed)."""
    lines = ["| env | configuration | reached | env steps | wall time (s) |", "|---|---|---|---|---|"]
    csv_rows = [["env_id", "config", "n", "n_reached", "steps", "steps_sd", "wall_time_s", "wall_time_s_sd"]]
    for (env_id, name), group in _by_env_and_config(_groups(runs)):
        found = [(r, _step_at_expert(r, window)) for r in group]
        reached = [(r, step) for r, step in found if step is not None]
        steps = mean_and_sd([step for _, step in reached]) if reached else (None, None)
        timed = [r["train_time_s"] * step / r["steps"][-1] for r, step in reached if r["train_time_s"] is not None]
        wall = mean_and_sd(timed) if reached and len(timed) == len(reached) else (None, None)
        lines.append(f"| {env_id} | {name} | {len(reached)}/{len(group)} | {_pm(*steps, 0)} | {_pm(*wall, 0)} |")
        csv_rows.append([env_id, name, len(group), len(reached), *steps, *wall])
    with open(os.path.join(out, "time_to_expert.csv"), "w", newline="") as file:
        csv.writer(file).writerows(csv_rows)
    title = (f"Time to expert: the training curve (trailing mean of {window} returns) first at normalised return "
             f"{TIME_TO_EXPERT_SCORE} (as in summary.md), μ ± σ over the seeds that reach it")
    return _write_markdown(out, "time_to_expert.md", title, lines) + ["time_to_expert.csv"]


def _step_at_expert(run: dict, window: int) -> Optional[int]:
    if run["expert_mean_return"] <= run["random_return"]:  # no scale: no level to reach
        return None
    level = return_at_score(TIME_TO_EXPERT_SCORE, run["expert_mean_return"], run["random_return"])
    return first_step_at(run["steps"], run["returns"], level, window)


def write_periodic_tests(runs: list[dict], out: str) -> list[str]:
    """periodic_tests.md/.csv: per env, a row per checkpoint and a column per configuration, the --eval-every
    test return at each checkpoint that every seed of the configuration reached, mu +- sigma over the seeds,
    and the normalised return (mean over the seeds): the checkpoints that a target such as "95 % by 200k" or
    "never below fixed by more than one seed-SD" is read at. A test belongs to the multiple of the run's
    eval_every at or below its step (or the one its evals.csv names), so PPO's tests (made at the end of the
    first rollout past each multiple) share a row with the others, and the cell says the step it was made at.
    Nothing where no run has periodic tests."""
    groups: dict[str, dict[str, list[dict]]] = {}
    for run in runs:
        if run["eval_steps"]:
            groups.setdefault(run["env_id"], {}).setdefault(run["config"], []).append(run)
    if not groups:
        return []
    lines = []
    csv_rows = [["env_id", "config", "n", "checkpoint", "global_step", "mean_return", "mean_return_sd",
                 "normalized_return"]]  # fmt: skip
    for env_id, configs in sorted(groups.items()):
        names = sorted(configs, key=config_order)
        tables = {name: _tests_by_checkpoint(configs[name]) for name in names}
        experts = {r["expert_mean_return"] for group in configs.values() for r in group}
        heading = f"## {env_id} (R̄_e = {experts.pop():.1f})" if len(experts) == 1 else f"## {env_id}"
        header = " | ".join(f"{name} (n={len(configs[name])})" for name in names)
        lines += [heading, "", f"| env steps | {header} |", "|---|" + "---|" * len(names)]
        for step in sorted(set().union(*tables.values())):
            cells = []
            for name in names:
                if step not in tables[name]:
                    cells.append("-")
                    continue
                tests = tables[name][step]
                mean, sd = mean_and_sd([value for value, _, _ in tests])
                scores = [score for _, score, _ in tests]
                score = float(np.mean(scores)) if all(math.isfinite(s) for s in scores) else None
                made_at = sorted({at for _, _, at in tests})
                where = "" if made_at == [step] else f", at {'/'.join(str(s) for s in made_at)}"
                cells.append(f"{_pm(mean, sd, 0)} ({_percent(score)}{where})")
                csv_rows.append([env_id, name, len(tests), step, max(made_at), mean, sd, score])
            label = f"{step // 1000}k" if step % 1000 == 0 else str(step)
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
        lines.append("")
    with open(os.path.join(out, "periodic_tests.csv"), "w", newline="") as file:
        csv.writer(file).writerows(csv_rows)
    title = ("Periodic test return (--eval-every), μ ± σ over seeds, and the normalised return in % (as in "
             "summary.md), at the steps every seed of a configuration reached")
    return _write_markdown(out, "periodic_tests.md", title, lines[:-1]) + ["periodic_tests.csv"]


def _tests_by_checkpoint(group: list[dict]) -> dict[int, list[tuple[float, float, int]]]:
    """checkpoint -> [(test return, its normalised return, the test's step)], one per seed, at the checkpoints
    every seed of the group reached."""
    at_step = [{checkpoint: (value, normalized_return(value, r["expert_mean_return"], r["random_return"]), step)
                for checkpoint, step, value in zip(r["eval_checkpoints"], r["eval_steps"], r["eval_returns"])}
               for r in group]  # fmt: skip
    return {step: [tests[step] for tests in at_step] for step in sorted(set.intersection(*(set(t) for t in at_step)))}


def _write_markdown(out: str, name: str, title: str, lines: list[str], note: Optional[str] = None) -> list[str]:
    with open(os.path.join(out, name), "w") as file:
        file.write(f"# {title}\n\n" + ("" if note is None else f"{note}\n\n") + "\n".join(lines) + "\n")
    return [name]


# ---------------------------------------------------------------------------------------------------
# Plots: one colour per configuration, a thin line or a dot per seed, the legend below the panels
# ---------------------------------------------------------------------------------------------------


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _steps_ticks():
    from matplotlib.ticker import FuncFormatter

    return FuncFormatter(lambda x, _: "0" if x == 0 else f"{x / 1e6:g}M" if abs(x) >= 1e6 else f"{x / 1e3:g}k")  # 250k


def _panels(plt, title: str, count: int, width: float = 4.5, height: float = 3.4, columns: Optional[int] = None):
    """count panels, in one row or in rows of `columns`; the spare ones of the last row are hidden."""
    columns = min(count, columns or count)
    rows = math.ceil(count / columns)
    size = max(7.0, width * columns)
    figure, axes = plt.subplots(rows, columns, figsize=(size, height * rows), squeeze=False, layout="constrained")
    figure.suptitle(textwrap.fill(title, int(9 * size)))  # a title no wider than the figure
    for spare in axes.flat[count:]:
        spare.set_visible(False)
    return figure, list(axes.flat[:count])


EXPERT_DATA_LABEL, EXPERT_POLICY_LABEL = r"expert data mean $\bar{R}_e$", "expert policy (test)"
RANDOM_LABEL, GAP_THRESHOLD_LABEL = "uniform random actions", "Γ* (gap controller)"
SEED_LABEL, MEAN_LABEL = "a seed", "mean over seeds"
REFERENCE_LABELS = (EXPERT_DATA_LABEL, EXPERT_POLICY_LABEL, RANDOM_LABEL, GAP_THRESHOLD_LABEL, SEED_LABEL, MEAN_LABEL)


def _save(plt, figure, out: str, name: str, legend_columns: int = 4) -> list[str]:
    """The figure, with one legend below its panels for every labelled line in them."""
    labelled = {}
    for axis in figure.axes:
        for handle, label in zip(*axis.get_legend_handles_labels()):
            labelled.setdefault(label, handle)
    labelled = dict(sorted(labelled.items(), key=lambda item: item[0] in REFERENCE_LABELS))  # the configurations first
    if labelled:  # as many columns as fit the figure's width (about 3 inches a label)
        columns = max(1, min(legend_columns, len(labelled), int(figure.get_figwidth() / 3.0)))
        figure.legend(list(labelled.values()), list(labelled), loc="outside lower center", fontsize=8, ncols=columns,
                      frameon=False)  # fmt: skip
    figure.savefig(os.path.join(out, name), dpi=110)
    plt.close(figure)
    return [name]


def _series_by_config(env_runs: list[dict], series_of: Callable[[dict], tuple[list, list]]) -> dict[str, list]:
    """config -> [(env steps, values)] of its seeds that have the series, in config_order."""
    drawn: dict[str, list] = {}
    for run in sorted(env_runs, key=lambda r: (config_order(r["config"]), r["seed"])):
        x, y = (np.asarray(v, dtype=np.float64) for v in series_of(run))
        if x.size:
            drawn.setdefault(run["config"], []).append((x, y))
    return drawn


def _seed_counts(drawn: dict[str, dict[str, list]]) -> dict[str, str]:
    """config -> "n=3", or "n=2–3" where the envs of a figure hold different numbers of its seeds."""
    counts: dict[str, set[int]] = {}
    for by_config in drawn.values():
        for name, series in by_config.items():
            counts.setdefault(name, set()).add(len(series))
    return {name: f"n={min(c)}" if len(c) == 1 else f"n={min(c)}–{max(c)}" for name, c in counts.items()}


def _mean_on_common_steps(series: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """The mean over seeds of curves y(x), each interpolated on the steps all of them cover (from the latest
    first step to the earliest last one): so that no seed is averaged at another's stage."""
    start, end = max(x[0] for x, _ in series), min(x[-1] for x, _ in series)
    steps = np.unique(np.concatenate([x[(x >= start) & (x <= end)] for x, _ in series]))
    if steps.size > 400:
        steps = np.linspace(start, end, 400)
    return steps, np.mean([np.interp(steps, x, y) for x, y in series], axis=0)


def _draw_seeds_and_mean(axis, series: list[tuple[np.ndarray, np.ndarray]], color: str, label: str) -> None:
    """A thin line per seed and, over them, their mean on the steps they all reached."""
    sparse = max(len(x) for x, _ in series) < 30  # periodic tests: mark the tests themselves
    if len(series) > 1:
        for x, y in series:
            axis.plot(x, y, color=color, linewidth=0.6, alpha=0.45, marker="o" if sparse else None, markersize=2)
    steps, mean = _mean_on_common_steps(series)
    axis.plot(steps, mean, color=color, linewidth=1.8, marker="o" if sparse else None, markersize=3, label=label)


def _reference_lines(axis, env_runs: list[dict], rows: list[dict], key: str) -> None:
    """R̄_e, the expert policy's own test and R_random, on a return axis (key "return") or a normalised one."""
    env_id, expert, floor = env_runs[0]["env_id"], env_runs[0]["expert_mean_return"], env_runs[0]["random_return"]
    yardstick = next((r for r in rows if r["env_id"] == env_id and r["config"] == EXPERT_POLICY_ROW), None)
    normalised = key == "normalized_return"
    axis.axhline(1.0 if normalised else expert, color="black", linestyle="--", linewidth=1, label=EXPERT_DATA_LABEL)
    if yardstick is not None and yardstick[key if normalised else "mean_return"] is not None:
        value = yardstick[key if normalised else "mean_return"]
        axis.axhline(value, color="gray", linestyle=":", linewidth=1.2, label=EXPERT_POLICY_LABEL)
    axis.axhline(0.0 if normalised else floor, color="gray", linestyle="-.", linewidth=0.9, label=RANDOM_LABEL)


def _curves_figure(plt, runs: list[dict], rows: list[dict], out: str, name: str, title: str, ylabel: str,
                   series_of: Callable[[dict], tuple[list, list]], returns: bool = False,
                   decorate: Optional[Callable] = None) -> list[str]:  # fmt: skip
    """name.png: per env with data, each configuration's series_of(run) = (env steps, values) per seed."""
    envs = sorted({r["env_id"] for r in runs if len(series_of(r)[0])})
    if not envs:
        return []
    drawn = {env_id: _series_by_config([r for r in runs if r["env_id"] == env_id], series_of) for env_id in envs}
    colors, counts = config_colors(config_columns(rows)), _seed_counts(drawn)
    figure, axes = _panels(plt, title, len(envs))
    for axis, env_id in zip(axes, envs):
        env_runs = [r for r in runs if r["env_id"] == env_id]
        for config, series in drawn[env_id].items():
            _draw_seeds_and_mean(axis, series, colors[config], f"{config} ({counts[config]})")
        if returns:
            _reference_lines(axis, env_runs, rows, "return")
        if decorate is not None:
            decorate(axis, env_runs)
        axis.set(title=env_id, xlabel="env steps", ylabel=ylabel)
        axis.xaxis.set_major_formatter(_steps_ticks())
    return _save(plt, figure, out, name)


def _gap_thresholds(axis, env_runs: list[dict]) -> None:
    """Γ*, below which the gap controller lowers w whatever the progress."""
    for threshold in sorted({r["gap_threshold"] for r in env_runs if r["gaps"] and r["gap_threshold"] is not None}):
        axis.axhline(threshold, color="black", linestyle="--", linewidth=1, label=GAP_THRESHOLD_LABEL)


def _weight_axis(axis, env_runs: list[dict]) -> None:
    """w from 0 (a little below, so that a line at w = 0 shows) to just above the largest w drawn."""
    top = max(0.05, 1.05 * max(max(r["weights"]) for r in env_runs if r["weights"]))
    axis.set_ylim(-0.02 * top, top)


def _points_figure(plt, per_env: dict[str, list[tuple[str, list[float]]]], colors: dict[str, str], title: str,
                   ylabel: str, references: Optional[Callable] = None,
                   columns: Optional[int] = None) -> tuple:  # fmt: skip
    """Per env, a column per configuration: a dot per seed and a bar at their mean."""
    width = max(3.2, 0.55 * max(len(v) for v in per_env.values()) + 1.5)
    figure, axes = _panels(plt, title, len(per_env), width=width, height=3.6, columns=columns)
    for axis, (env_id, columns) in zip(axes, per_env.items()):
        for index, (config, values) in enumerate(columns):
            offsets = (np.arange(len(values)) - (len(values) - 1) / 2) * 0.12  # the seeds side by side
            axis.plot(index + offsets, values, "o", color=colors[config], markersize=4, alpha=0.8)
            axis.hlines(np.mean(values), index - 0.3, index + 0.3, color=colors[config], linewidth=2.2)
        if references is not None:
            references(axis, env_id)
        axis.set_xticks(range(len(columns)), [config for config, _ in columns], rotation=35, ha="right", fontsize=8)
        axis.set_xlim(-0.6, len(columns) - 0.4)
        axis.set(title=env_id, ylabel=ylabel)
    figure.axes[0].plot([], [], "o", color="gray", markersize=4, label=SEED_LABEL)
    figure.axes[0].plot([], [], "-", color="gray", linewidth=2.2, label=MEAN_LABEL)
    return figure, axes


def _per_seed(runs: list[dict], rows: list[dict], value: Callable[[dict], float], configs: Optional[list[str]] = None
              ) -> dict[str, list[tuple[str, list[float]]]]:  # fmt: skip
    """env -> [(configuration, value(run) per seed)], in config_order, the seeds in their order; configurations
    whose value is not finite for every seed are left out."""
    per_env = {}
    for env_id in sorted({r["env_id"] for r in runs}):
        columns = []
        env_rows = [r for r in rows if r["env_id"] == env_id and r["config"] != EXPERT_POLICY_ROW]
        for config in configs or config_columns(env_rows):
            group = sorted((r for r in runs if (r["env_id"], r["config"]) == (env_id, config)), key=lambda r: r["seed"])
            values = [value(r) for r in group]
            if values and all(math.isfinite(v) for v in values):
                columns.append((config, values))
        if columns:
            per_env[env_id] = columns
    return per_env


def _expert_surpassing(run: dict) -> float:
    return test_report(run["test_returns"], run["expert_mean_return"], run["random_return"])["expert_surpassing_rate"]


def plot_normalised_return_by_config(plt, runs: list[dict], rows: list[dict], out: str, name: str, title: str,
                                     configs: Optional[list[str]] = None,
                                     columns: Optional[int] = None) -> list[str]:  # fmt: skip
    """name.png: per env, each configuration's normalised final test return, a dot per seed (Table II)."""
    per_env = _per_seed(runs, rows, lambda r: r["score"], configs)
    if not per_env:
        return []

    def references(axis, env_id):
        _reference_lines(axis, [r for r in runs if r["env_id"] == env_id], rows, "normalized_return")

    colors = config_colors(config_columns(rows))
    figure, _ = _points_figure(plt, per_env, colors, title, "normalised return", references, columns)
    return _save(plt, figure, out, name)


def plot_expert_surpassing_by_config(plt, runs: list[dict], rows: list[dict], out: str) -> list[str]:
    """expert_surpassing_by_config.png: P_E per seed, for the envs where some configuration's P_E is above 0."""
    per_env = {env_id: columns for env_id, columns in _per_seed(runs, rows, _expert_surpassing).items()
               if any(v > 0 for _, values in columns for v in values)}  # fmt: skip
    if not per_env:
        return []
    figure, axes = _points_figure(plt, per_env, config_colors(config_columns(rows)),
                                  "Expert-surpassing rate P_E of the final test (Table II)", "P_E (%)")  # fmt: skip
    for axis in axes:
        axis.set_ylim(-3, 103)
    return _save(plt, figure, out, "expert_surpassing_by_config.png")


def plot_against_alpha(plt, runs: list[dict], rows: list[dict], out: str) -> list[str]:
    """Fig. 3, where an env's runs try more than one alpha > 0: the normalised return against alpha, a dot per
    seed, and P_E against alpha for the envs where some P_E is above 0."""
    by_env = {}
    for env_id in sorted({r["env_id"] for r in runs}):
        points = sorted((r for r in runs if r["env_id"] == env_id and r["alpha"] is not None and r["alpha"] > 0),
                        key=lambda r: (r["alpha"], config_order(r["config"]), r["seed"]))  # fmt: skip
        if len({r["alpha"] for r in points}) > 1:
            by_env[env_id] = points
    if not by_env:
        return []
    colors, written = config_colors(config_columns(rows)), []
    for name, value, label, title in (
        ("normalised_return_vs_alpha.png", lambda r: r["score"], "normalised return",
         "Normalised final test return against α"),
        ("expert_surpassing_vs_alpha.png", _expert_surpassing, "P_E (%)", "Expert-surpassing rate P_E against α"),
    ):  # fmt: skip
        shown = {env_id: points for env_id, points in by_env.items() if name.startswith("normalised")
                 or any(_expert_surpassing(r) > 0 for r in points)}  # fmt: skip
        if not shown:
            continue
        figure, axes = _panels(plt, f"{title}: a dot per seed, the line through their means", len(shown))
        for axis, (env_id, points) in zip(axes, shown.items()):
            alphas = sorted({r["alpha"] for r in points})
            means = [np.mean([value(r) for r in points if r["alpha"] == alpha]) for alpha in alphas]
            axis.plot(alphas, means, color="gray", linewidth=1.2, label=MEAN_LABEL)
            for config in sorted({r["config"] for r in points}, key=config_order):
                group = [r for r in points if r["config"] == config]
                axis.plot([r["alpha"] for r in group], [value(r) for r in group], "o", color=colors[config],
                          markersize=4, label=config)  # fmt: skip
            if name.startswith("normalised"):
                _reference_lines(axis, points, rows, "normalized_return")
            axis.set(title=env_id, xlabel="α", ylabel=label, xscale="log")
        written += _save(plt, figure, out, name)
    return written


def plot_report(runs: list[dict], rows: list[dict], out: str, window: int) -> list[str]:
    plt = _pyplot()
    adaptive = [r for r in runs if r["adaptive"]]  # w and Γ: only where a controller moves w
    between = "a thin line per seed, their mean on the steps all reached"
    written = _curves_figure(plt, runs, rows, out, "training_return_by_config.png",
                             f"Training return (trailing mean of {window} episodes) against env steps: {between}",
                             "episodic return", lambda r: (r["steps"], _smoothed(r["returns"], window)),
                             returns=True)  # fmt: skip
    written += _curves_figure(plt, runs, rows, out, "test_return_by_config.png",
                              f"Deterministic test return (--eval-every) against env steps: {between}", "test return",
                              lambda r: (r["eval_steps"], r["eval_returns"]), returns=True)  # fmt: skip
    written += _curves_figure(plt, adaptive, rows, out, "exploration_weight_per_seed.png",
                              f"Exploration weight w of the adaptive configurations: {between}", "w",
                              lambda r: (r["steps"], r["weights"]), decorate=_weight_axis)  # fmt: skip
    written += _curves_figure(plt, adaptive, rows, out, "imitation_gap_per_seed.png",
                              f"The controller's imitation gap Γ: {between}", "Γ",
                              lambda r: (r["gap_steps"], r["gaps"]), decorate=_gap_thresholds)  # fmt: skip
    written += plot_normalised_return_by_config(plt, runs, rows, out, "normalised_return_by_config.png",
                                                "Normalised final test return (Table II): a dot per seed")  # fmt: skip
    written += plot_expert_surpassing_by_config(plt, runs, rows, out)
    written += plot_against_alpha(plt, runs, rows, out)
    return written


def _smoothed(values, window: int) -> np.ndarray:
    values = np.asarray(values, dtype=np.float64)
    if values.size < window:
        return values
    cumulative = np.concatenate([[0.0], np.cumsum(values)])
    head = cumulative[1:window] / np.arange(1, window)  # growing window until W episodes exist
    return np.concatenate([head, (cumulative[window:] - cumulative[:-window]) / window])


# ---------------------------------------------------------------------------------------------------
# The summary across envs (Table II): the headline figure, and rliable's aggregate with its intervals
# ---------------------------------------------------------------------------------------------------

BOOTSTRAP_SEED = 0  # the stratified bootstrap's draws, so that the summary is the same file on every rebuild
BOOTSTRAP_RESAMPLES = 2000


def summary_methods(runs: list[dict]) -> tuple[list[str], list[str], list[str]]:
    """The envs, the configurations run with the same seeds in every env (the methods compared, in
    config_order), and the configurations left out."""
    envs = sorted({r["env_id"] for r in runs})
    seeds = {key: {r["seed"] for r in group} for key, group in _groups(runs).items()}
    names = sorted({r["config"] for r in runs}, key=config_order)
    methods = [name for name in names if len({frozenset(seeds.get((env_id, name), ())) for env_id in envs}) == 1]
    return envs, methods, [name for name in names if name not in methods]


def score_matrices(runs: list[dict], envs: list[str], methods: list[str]) -> dict[str, np.ndarray]:
    """method -> its normalised final test returns, seeds x envs (rliable's layout). Raises InputError where
    one is not finite (an R̄_e not above R_random)."""
    scores = {}
    for name in methods:
        by_seed = sorted((r for r in runs if r["config"] == name), key=lambda r: r["seed"])
        columns = [[r["score"] for r in by_seed if r["env_id"] == env_id] for env_id in envs]
        scores[name] = np.array(columns, dtype=np.float64).T
        if not np.all(np.isfinite(scores[name])):
            raise InputError(f"{name}: a normalised return is not finite (R̄_e not above R_random in some env)")
    return scores


def _seeded(compute: Callable):
    """compute() with NumPy's global generator seeded with BOOTSTRAP_SEED, and put back afterwards: rliable's
    StratifiedBootstrap draws its resamples from that generator (its random_state does not reach them)."""
    state = np.random.get_state()
    np.random.seed(BOOTSTRAP_SEED)
    try:
        return compute()
    finally:
        np.random.set_state(state)


def aggregate_estimates(scores: dict[str, np.ndarray]) -> tuple[dict, dict]:
    """rliable's IQM and optimality gap of each method's scores, and their stratified-bootstrap 95 % intervals:
    ({method: [IQM, gap]}, {method: [[IQM low, gap low], [IQM high, gap high]]})."""
    from rliable import library, metrics

    def both(values):
        return np.array([metrics.aggregate_iqm(values), metrics.aggregate_optimality_gap(values)])

    return _seeded(lambda: library.get_interval_estimates(scores, both, reps=BOOTSTRAP_RESAMPLES))


def performance_profiles(scores: dict[str, np.ndarray], taus: np.ndarray) -> tuple[dict, dict]:
    """rliable's performance profile (its score distribution: the share of runs whose score is above tau) and
    its 95 % band."""
    from rliable import library

    def share_above(values, thresholds):  # rliable's score distribution, at every tau in one comparison
        return (values.reshape(-1, 1) > np.asarray(thresholds)).mean(axis=0)

    return _seeded(lambda: library.create_performance_profile(scores, taus, custom_profile_func=share_above,
                                                              reps=BOOTSTRAP_RESAMPLES))  # fmt: skip


def _interval(point: float, low: float, high: float) -> str:
    return f"{100 * point:.1f} ({100 * low:.1f} to {100 * high:.1f})"


def write_summary(runs: list[dict], out: str) -> list[str]:
    """headline.png/.csv (per env, each method's normalised final test return, a dot per seed), aggregate.png
    and aggregate.csv with performance_profile.csv (rliable over the envs), and table2_compact.md/.csv."""
    envs, methods, left_out = summary_methods(runs)
    if not methods:
        raise InputError("no configuration was run with the same seeds in every env: nothing to aggregate")
    scores = score_matrices(runs, envs, methods)
    points, intervals = aggregate_estimates(scores)
    os.makedirs(out, exist_ok=True)
    rows = summarize(runs, 1)
    plt = _pyplot()
    written = plot_normalised_return_by_config(plt, runs, rows, out, "headline.png",
                                               "Normalised final test return per env: a dot per seed", methods,
                                               columns=2)  # fmt: skip
    with open(os.path.join(out, "headline.csv"), "w", newline="") as file:
        csv.writer(file).writerows([["env_id", "config", "seed", "normalized_return"],
                                    *sorted([r["env_id"], r["config"], r["seed"], r["score"]] for r in runs
                                            if r["config"] in methods)])  # fmt: skip
    written += ["headline.csv"] + _write_aggregate(plt, scores, points, intervals, out)
    return written + _write_compact_table(rows, envs, methods, left_out, scores, points, intervals, out)


def _write_aggregate(plt, scores: dict, points: dict, intervals: dict, out: str) -> list[str]:
    """aggregate.png: IQM and optimality gap with their intervals, and the performance profiles; their csv."""
    methods, colors = list(scores), config_colors(list(scores))
    highest = max(float(s.max()) for s in scores.values())
    taus = np.linspace(0.0, max(1.1, math.ceil(10 * highest) / 10), 111)
    profiles, bands = performance_profiles(scores, taus)
    runs_each = {name: scores[name].size for name in methods}
    figure, axes = plt.subplots(1, 3, figsize=(13.0, 3.6), layout="constrained", width_ratios=(1, 1, 1.4))
    figure.suptitle(f"Over the {next(iter(scores.values())).shape[1]} envs and every seed: stratified-bootstrap 95 % "
                    f"intervals (rliable)")  # fmt: skip
    for column, title in enumerate(("IQM (higher is better)", "optimality gap (lower is better)")):
        axis = axes[column]
        for row, name in enumerate(methods):
            low, high = intervals[name][0][column], intervals[name][1][column]
            axis.barh(row, high - low, left=low, height=0.6, color=colors[name], alpha=0.6)
            axis.vlines(points[name][column], row - 0.3, row + 0.3, color="black", linewidth=1.5)
        axis.set_yticks(range(len(methods)), [f"{name} ({runs_each[name]} runs)" for name in methods], fontsize=8)
        axis.set(title=title, xlabel="normalised return")
        axis.invert_yaxis()
    for name in methods:
        axes[2].plot(taus, profiles[name], color=colors[name], linewidth=1.6, label=name)
        axes[2].fill_between(taus, bands[name][0], bands[name][1], color=colors[name], alpha=0.15, linewidth=0)
    axes[2].axvline(1.0, color="black", linestyle="--", linewidth=1, label=EXPERT_DATA_LABEL)
    axes[2].set(title="performance profile", xlabel="normalised return τ", ylabel="share of runs above τ",
                ylim=(0, 1.02), xlim=(taus[0], taus[-1]))  # fmt: skip
    written = _save(plt, figure, out, "aggregate.png", legend_columns=len(methods) + 1)
    header = ["config", "runs", "iqm", "iqm_low", "iqm_high", "optimality_gap", "optimality_gap_low",
              "optimality_gap_high"]  # fmt: skip
    with open(os.path.join(out, "aggregate.csv"), "w", newline="") as file:
        csv.writer(file).writerows([header, *[[name, runs_each[name], *[value for column in (0, 1) for value in (
            points[name][column], intervals[name][0][column], intervals[name][1][column])]] for name in methods]])
    with open(os.path.join(out, "performance_profile.csv"), "w", newline="") as file:
        csv.writer(file).writerows([["config", "tau", "share_above", "share_above_low", "share_above_high"],
                                    *[[name, tau, profiles[name][i], bands[name][0][i], bands[name][1][i]]
                                      for name in methods for i, tau in enumerate(taus)]])  # fmt: skip
    return written + ["aggregate.csv", "performance_profile.csv"]


def _write_compact_table(rows: list[dict], envs: list[str], methods: list[str], left_out: list[str], scores: dict,
                         points: dict, intervals: dict, out: str) -> list[str]:  # fmt: skip
    """table2_compact.md/.csv: per env and method the normalised final test return, mu +- sigma over seeds, in %,
    and the aggregate over the envs."""
    cell = {(r["env_id"], r["config"]): r for r in rows}
    floors = ", ".join(f"{cell[(env_id, methods[0])]['random_return']:.1f} ({env_id})" for env_id in envs)
    note = (f"{NORMALISED_RETURN}; here R_random = {floors}. Each cell is μ ± σ over the seeds. The last two rows "
            f"aggregate every env and seed with rliable: the interquartile mean (IQM) and the optimality gap (the mean "
            f"shortfall below R̄_e), each with its stratified-bootstrap 95 % interval ({BOOTSTRAP_RESAMPLES} "
            f"resamples).")
    if left_out:
        note += f" Not run with the same seeds in every env, so left out: {', '.join(left_out)}."
    lines = ["| env | " + " | ".join(f"{name} (n={scores[name].shape[0]})" for name in methods) + " |",
             "|---|" + "---|" * len(methods)]  # fmt: skip
    csv_rows = [["env_id", "config", "n", "normalized_return", "normalized_return_sd"]]
    for env_id in envs:
        found = [cell[(env_id, name)] for name in methods]
        lines.append(f"| {env_id} | " + " | ".join(_pm(100 * r["normalized_return"], 100 * r["normalized_return_sd"])
                                                    for r in found) + " |")  # fmt: skip
        csv_rows += [[env_id, r["config"], r["n"], r["normalized_return"], r["normalized_return_sd"]] for r in found]
    for column, label in enumerate(("IQM (95 % CI)", "optimality gap (95 % CI)")):
        cells = [_interval(points[name][column], intervals[name][0][column], intervals[name][1][column])
                 for name in methods]  # fmt: skip
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    with open(os.path.join(out, "table2_compact.csv"), "w", newline="") as file:
        csv.writer(file).writerows(csv_rows)
    title = "Table II: the normalised final test return (%) per env and method"
    return _write_markdown(out, "table2_compact.md", title, lines, note) + ["table2_compact.csv"]


def report(args: ReportArgs) -> tuple[list[str], list[str]]:
    if args.window < 1:
        raise InputError("--window must be >= 1")
    runs, skipped = collect_runs(args.runs, args.experts_dir)
    try:
        os.makedirs(args.out, exist_ok=True)
    except OSError as error:
        raise InputError(f"--out {args.out}: cannot make the folder ({error.strerror or error})") from None
    rows = summarize(runs, args.window)
    written = write_tables(rows, args.out) + write_time_to_expert(runs, args.out, args.window)
    written += write_periodic_tests(runs, args.out)
    written += plot_report(runs, rows, args.out, args.window)
    return written, skipped
