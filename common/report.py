"""`python evaluate.py report`: the paper's tables and plots from a folder of runs, mu +- sigma over seeds.

Everything is recomputed from the runs' raw files (config.json, episodes.csv, evals.csv, eval.json, and an
adaptive run's controller.csv from benchmarks/collect_results.py), so the report regenerates from committed
results."""

from __future__ import annotations

import csv
import glob
import json
import math
import os
import re
from dataclasses import dataclass

import numpy as np

from common.files import InputError
import evaluate  # the metrics; a module reference, so that evaluate.py may import this file lazily



@dataclass
class ReportArgs:
    runs: str
    """a folder holding runs (a sweep's results folder, or any folder with runs/<run_name>/ inside)"""
    out: str
    """where the tables (markdown and CSV) and the plots (PNG) go"""
    window: int = 20
    """W for the convergence episode and the smoothing of the reward curves"""


def read_run(run_dir: str) -> dict:
    """A run's config, training episodes and test returns. Raises InputError saying what is missing."""
    try:
        with open(os.path.join(run_dir, "config.json")) as file:
            config = json.load(file)
        env_id, name, seed = config["env_id"], config["exp_name"], int(config["seed"])
        if not (isinstance(env_id, str) and isinstance(name, str)):
            raise TypeError("env_id and exp_name must be strings")
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as error:
        raise InputError(f"{run_dir}: unreadable config.json ({type(error).__name__}: {error})") from None
    alpha = config.get("alpha")
    alpha = alpha if isinstance(alpha, (int, float)) and not isinstance(alpha, bool) and math.isfinite(alpha) else None
    eval_every = config.get("eval_every")  # the periodic tests' interval: a test at step t belongs to checkpoint t - t % eval_every
    eval_every = eval_every if isinstance(eval_every, int) and not isinstance(eval_every, bool) and eval_every > 0 else None
    try:
        with open(os.path.join(run_dir, "episodes.csv"), newline="") as file:
            rows = list(csv.DictReader(file))
        steps = [int(row["global_step"]) for row in rows]
        returns = [float(row["return"]) for row in rows]
        weights = [float(row["exploration_weight"]) for row in rows]
    except (OSError, ValueError, KeyError, TypeError, csv.Error) as error:
        raise InputError(f"{run_dir}: unreadable episodes.csv ({type(error).__name__}: {error})") from None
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
    if not all(math.isfinite(value) for value in [*returns, *test_returns, expert_mean]):
        raise InputError(f"{run_dir}: holds a NaN or inf return (in episodes.csv or eval.json)")
    expert_policy = report.get("expert_policy")
    try:  # the expert actor's own test, the yardstick row; optional
        expert_policy_returns = [float(r) for r in expert_policy["returns"]] if isinstance(expert_policy, dict) else []
    except (KeyError, TypeError, ValueError):
        expert_policy_returns = []
    train_time = report.get("train_time_s")  # the training wall time, where the script records it; optional
    train_time = float(train_time) if isinstance(train_time, (int, float)) and not isinstance(train_time, bool) and math.isfinite(train_time) else None
    eval_steps, eval_returns = _read_series(os.path.join(run_dir, "evals.csv"), "mean_return")  # --eval-every's tests
    eval_checkpoints = _read_checkpoints(os.path.join(run_dir, "evals.csv"), eval_steps, eval_every)
    gap_steps, gaps = _read_series(os.path.join(run_dir, "controller.csv"), "imitation_gap")  # an adaptive run's trace
    threshold = config.get("gap_threshold") if config.get("controller") == "gap" else None
    threshold = float(threshold) if isinstance(threshold, (int, float)) and not isinstance(threshold, bool) and math.isfinite(threshold) else None
    return {"dir": run_dir, "env_id": env_id, "config": name, "seed": seed, "alpha": alpha, "eval_every": eval_every,
            "steps": steps, "returns": returns, "weights": weights, "test_returns": test_returns,
            "expert_mean_return": expert_mean, "eval_steps": eval_steps, "eval_returns": eval_returns, "eval_checkpoints": eval_checkpoints,
            "gap_steps": gap_steps, "gaps": gaps, "gap_threshold": threshold,
            "expert_policy_returns": [r for r in expert_policy_returns if math.isfinite(r)], "train_time_s": train_time}  # fmt: skip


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


def collect_runs(root: str) -> tuple[list[dict], list[str]]:
    """Every run under `root` (a folder with config.json), and one line per run that was skipped."""
    if not os.path.isdir(root):
        raise InputError(f"--runs {root}: not a folder")
    run_dirs = sorted(os.path.dirname(path) for path in glob.glob(os.path.join(root, "**", "config.json"), recursive=True))
    run_dirs = [d for d in run_dirs if os.path.exists(os.path.join(d, "episodes.csv"))]
    if not run_dirs:
        raise InputError(f"--runs {root}: no runs found (a run is a folder with config.json and episodes.csv)")
    runs, skipped = [], []
    for run_dir in run_dirs:
        try:
            runs.append(read_run(run_dir))
        except InputError as error:
            skipped.append(str(error))
    if not runs:
        raise InputError(f"--runs {root}: none of the {len(run_dirs)} runs can be reported: {skipped[0]}")
    return runs, skipped


_NUMBER = re.compile(r"(\d+(?:\.\d+)?(?:e[-+]?\d+)?)")


# The paper's configurations, in the order of its Table II (the baselines, then the method) with Table III's
# two extra rows where that table has them: the report's columns and rows read in this order.
PAPER_ORDER = ("ppo_gail", "td3_gail", "sac_gail", "plain", "fixed", "adaptive_unbounded", "adaptive")


def config_order(name: str) -> tuple:
    """A sort key: the paper's configurations first, in PAPER_ORDER; then any other name, reading its numbers
    as numbers, so that alpha_1e-4, alpha_5e-4, alpha_5e-3 and alpha_1e-2 come in the order of their values,
    not of their spelling."""
    rank = PAPER_ORDER.index(name) if name in PAPER_ORDER else len(PAPER_ORDER)
    return (rank, *((1, float(part), "") if index % 2 else (0, 0.0, part) for index, part in enumerate(_NUMBER.split(name)) if part))


def _by_env_and_config(groups: dict) -> list:
    return sorted(groups.items(), key=lambda item: (item[0][0], config_order(item[0][1])))


TEST_METRICS = ("mean_return", "expert_surpassing_rate", "normalized_return", "reward_sd")


def metrics_over(tests: list[tuple[list[float], float]]) -> dict[str, float]:
    """mu and sigma (as key and key_sd) of each of evaluate.test_report's metrics over tests, each (returns, R_e)."""
    reports = [evaluate.test_report(returns, expert_mean) for returns, expert_mean in tests]
    row = {}
    for key in TEST_METRICS:
        row[key], row[f"{key}_sd"] = evaluate.mean_and_sd([report[key] for report in reports])
    return row


def summarize(runs: list[dict], window: int) -> list[dict]:
    """One row per (env, configuration): mu and sigma over seeds, recomputed from the raw returns."""
    groups: dict[tuple[str, str], list[dict]] = {}
    for run in runs:
        groups.setdefault((run["env_id"], run["config"]), []).append(run)
    rows = []
    for (env_id, name), group in _by_env_and_config(groups):
        converged = [c for c in (evaluate.convergence_episode(r["returns"], window) for r in group) if c is not None]
        row = {"env_id": env_id, "config": name, "n": len(group), "seeds": sorted(r["seed"] for r in group),
               "alpha": group[0]["alpha"], "expert_mean_return": group[0]["expert_mean_return"]}  # fmt: skip
        row.update(metrics_over([(r["test_returns"], r["expert_mean_return"]) for r in group]))
        row["convergence_episode"], row["convergence_episode_sd"] = evaluate.mean_and_sd(converged) if converged else (None, None)
        row["n_converged"] = len(converged)
        times = [r["train_time_s"] for r in group if r["train_time_s"] is not None]
        row["train_time_s"], row["train_time_s_sd"] = evaluate.mean_and_sd(times) if len(times) == len(group) else (None, None)
        rows.append(row)
    for env_id in sorted({run["env_id"] for run in runs}):  # the yardstick: the expert policy's own test
        # Runs copy the test that sat beside the experts file when they ended, so a folder of runs made
        # before and after that test was redone holds two: each distinct test is one sample of the row.
        tests = {tuple(r["expert_policy_returns"]): r["expert_mean_return"] for r in runs if r["env_id"] == env_id and r["expert_policy_returns"]}
        if not tests:
            continue
        row = {"env_id": env_id, "config": EXPERT_POLICY_ROW, "n": len(tests), "seeds": [], "alpha": None, "expert_mean_return": next(iter(tests.values())),
               "convergence_episode": None, "convergence_episode_sd": None, "n_converged": 0, "train_time_s": None, "train_time_s_sd": None}  # fmt: skip
        row.update(metrics_over(list(tests.items())))
        rows.append(row)
    return rows


EXPERT_POLICY_ROW = "expert policy"


def _pm(mean, sd, digits=1) -> str:
    return "-" if mean is None else f"{mean:.{digits}f} ± {sd:.{digits}f}"


def write_tables(rows: list[dict], out: str) -> list[str]:
    written = []
    # Table III's columns for every (env, configuration)
    columns = ["env_id", "config", "n", "mean_return", "mean_return_sd", "expert_surpassing_rate", "expert_surpassing_rate_sd",
               "normalized_return", "normalized_return_sd", "reward_sd", "reward_sd_sd", "convergence_episode",
               "convergence_episode_sd", "n_converged", "expert_mean_return", "train_time_s", "train_time_s_sd"]  # fmt: skip
    with open(os.path.join(out, "summary.csv"), "w", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=columns, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    lines = ["| env | configuration | n | mean test reward | P_E (%) | normalised return | reward SD | convergence episode | train time (s) |",
             "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        convergence = _pm(r["convergence_episode"], r["convergence_episode_sd"], 0) + f" ({r['n_converged']}/{r['n']})"
        lines.append(f"| {r['env_id']} | {r['config']} | {r['n']} | {_pm(r['mean_return'], r['mean_return_sd'])} | "
                     f"{_pm(r['expert_surpassing_rate'], r['expert_surpassing_rate_sd'])} | "
                     f"{_pm(r['normalized_return'], r['normalized_return_sd'], 3)} | {_pm(r['reward_sd'], r['reward_sd_sd'])} | "
                     f"{convergence} | {_pm(r['train_time_s'], r['train_time_s_sd'], 0)} |")  # fmt: skip
    written += _write_markdown(out, "summary.md", "Test results, μ ± σ over seeds (Table III's columns)", lines)
    # Table II: per env and configuration, P_E, and the test return beside its share of R_e
    written += _write_pivot(rows, out, "table2_expert_surpassing", "Expert-surpassing rate P_E (%), μ ± σ over seeds (Table II)",
                            lambda r: f"{_pm(r['expert_surpassing_rate'], r['expert_surpassing_rate_sd'])} (n={r['n']})",
                            {"P_E": "expert_surpassing_rate", "P_E_sd": "expert_surpassing_rate_sd"})  # fmt: skip
    written += _write_pivot(rows, out, "table2_test_return", "Mean test reward, μ ± σ over seeds, and the normalised return as % of R_e (Table II)",
                            lambda r: f"{_pm(r['mean_return'], r['mean_return_sd'])} ({100 * r['normalized_return']:.1f} %, n={r['n']})",
                            {"mean_return": "mean_return", "mean_return_sd": "mean_return_sd", "normalized_return": "normalized_return",
                             "normalized_return_sd": "normalized_return_sd"})  # fmt: skip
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
        csv_rows.append([env_id, *[v for r in found for v in ((*[None] * len(csv_keys), 0) if r is None else (*[r[k] for k in csv_keys.values()], r["n"]))]])
    with open(os.path.join(out, f"{name}.csv"), "w", newline="") as file:
        csv.writer(file).writerows(csv_rows)
    return _write_markdown(out, f"{name}.md", title, lines) + [f"{name}.csv"]


TIME_TO_EXPERT_LEVEL = 0.9  # of R_e


def write_time_to_expert(runs: list[dict], out: str, window: int) -> list[str]:
    """time_to_expert.md/.csv: per env and configuration, the env steps at which the training curve (the
    trailing mean of W returns) first reaches 90 % of R_e, mu +- sigma over the seeds that reach it, and
    the wall time there where the run records its training time (steps there / all steps x train time,
    so at the run's average speed)."""
    groups: dict[tuple[str, str], list[dict]] = {}
    for run in runs:
        groups.setdefault((run["env_id"], run["config"]), []).append(run)
    lines = ["| env | configuration | reached | env steps | wall time (s) |", "|---|---|---|---|---|"]
    csv_rows = [["env_id", "config", "n", "n_reached", "steps", "steps_sd", "wall_time_s", "wall_time_s_sd"]]
    for (env_id, name), group in _by_env_and_config(groups):
        found = [(r, evaluate.first_step_at(r["steps"], r["returns"], TIME_TO_EXPERT_LEVEL * r["expert_mean_return"], window)) for r in group]
        reached = [(r, step) for r, step in found if step is not None]
        steps = evaluate.mean_and_sd([step for _, step in reached]) if reached else (None, None)
        timed = [r["train_time_s"] * step / r["steps"][-1] for r, step in reached if r["train_time_s"] is not None]
        wall = evaluate.mean_and_sd(timed) if reached and len(timed) == len(reached) else (None, None)
        lines.append(f"| {env_id} | {name} | {len(reached)}/{len(group)} | {_pm(*steps, 0)} | {_pm(*wall, 0)} |")
        csv_rows.append([env_id, name, len(group), len(reached), *steps, *wall])
    with open(os.path.join(out, "time_to_expert.csv"), "w", newline="") as file:
        csv.writer(file).writerows(csv_rows)
    title = f"Time to expert: the training curve (trailing mean of {window} returns) first at 90 % of R_e, μ ± σ over the seeds that reach it"
    return _write_markdown(out, "time_to_expert.md", title, lines) + ["time_to_expert.csv"]


def write_periodic_tests(runs: list[dict], out: str) -> list[str]:
    """periodic_tests.md/.csv: per env, a row per checkpoint and a column per configuration, the --eval-every
    test return at each checkpoint that every seed of the configuration reached, mu +- sigma over the seeds
    and as % of R_e: the checkpoints that a target such as "95 % by 200k" or "never below fixed by more
    than one seed-SD" is read at. A test belongs to the multiple of the run's eval_every at or below its
    step (or the one its evals.csv names), so PPO's tests (made at the end of the first rollout past each
    multiple) share a row with the others, and the cell says the step it was made at. Nothing where no
    run has periodic tests."""
    groups: dict[str, dict[str, list[dict]]] = {}
    for run in runs:
        if run["eval_steps"]:
            groups.setdefault(run["env_id"], {}).setdefault(run["config"], []).append(run)
    if not groups:
        return []
    lines, csv_rows = [], [["env_id", "config", "n", "checkpoint", "global_step", "mean_return", "mean_return_sd", "percent_of_expert_mean"]]
    for env_id, configs in sorted(groups.items()):
        tables = {}  # configuration -> checkpoint -> [(test return, that run's R_e, the test's step)], one per seed
        for name, group in sorted(configs.items(), key=lambda item: config_order(item[0])):
            at_step = [{checkpoint: (value, r["expert_mean_return"], step)
                        for checkpoint, step, value in zip(r["eval_checkpoints"], r["eval_steps"], r["eval_returns"])} for r in group]  # fmt: skip
            tables[name] = {step: [tests[step] for tests in at_step] for step in sorted(set.intersection(*(set(t) for t in at_step)))}
        steps = sorted(set().union(*tables.values()))
        experts = {r["expert_mean_return"] for group in configs.values() for r in group}
        heading = f"## {env_id} (R̄_e = {experts.pop():.1f})" if len(experts) == 1 else f"## {env_id}"
        names = list(tables)
        lines += [heading, "", "| env steps | " + " | ".join(f"{name} (n={len(configs[name])})" for name in names) + " |",
                  "|---|" + "---|" * len(names)]  # fmt: skip
        for step in steps:
            cells = []
            for name in names:
                if step not in tables[name]:
                    cells.append("-")
                    continue
                tests = tables[name][step]
                mean, sd = evaluate.mean_and_sd([value for value, _, _ in tests])
                percent = 100 * float(np.mean([value / expert for value, expert, _ in tests]))
                made_at = sorted({at for _, _, at in tests})
                where = "" if made_at == [step] else f", at {'/'.join(str(s) for s in made_at)}"
                cells.append(f"{_pm(mean, sd, 0)} ({percent:.1f} %{where})")
                csv_rows.append([env_id, name, len(tests), step, max(made_at), mean, sd, percent])
            label = f"{step // 1000}k" if step % 1000 == 0 else str(step)
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
        lines.append("")
    with open(os.path.join(out, "periodic_tests.csv"), "w", newline="") as file:
        csv.writer(file).writerows(csv_rows)
    title = "Periodic test return (--eval-every), μ ± σ over seeds, at the steps every seed of a configuration reached"
    return _write_markdown(out, "periodic_tests.md", title, lines[:-1]) + ["periodic_tests.csv"]


def _write_markdown(out: str, name: str, title: str, lines: list[str]) -> list[str]:
    with open(os.path.join(out, name), "w") as file:
        file.write(f"# {title}\n\n" + "\n".join(lines) + "\n")
    return [name]


def _smoothed(values, window: int) -> np.ndarray:
    values = np.asarray(values, dtype=np.float64)
    if values.size < window:
        return values
    cumulative = np.concatenate([[0.0], np.cumsum(values)])
    head = cumulative[1:window] / np.arange(1, window)  # growing window until W episodes exist
    return np.concatenate([head, (cumulative[window:] - cumulative[:-window]) / window])


def plot_report(runs: list[dict], rows: list[dict], out: str, window: int) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter

    steps_ticks = FuncFormatter(lambda x, _: "0" if x == 0 else f"{x / 1e6:g}M" if abs(x) >= 1e6 else f"{x / 1e3:g}k")  # 250k, not 250000

    envs = sorted({r["env_id"] for r in runs})
    configs = config_columns(rows)
    colors = {name: plt.get_cmap("tab10")(i % 10) for i, name in enumerate(configs)}
    written = []

    def panels(title):
        figure, axes = plt.subplots(1, len(envs), figsize=(max(7.0, 4.5 * len(envs)), 3.6), squeeze=False)
        figure.suptitle(title)
        return figure, axes[0]

    def two_rows(title):  # P_E above, the normalised return below, a column per env
        figure, axes = plt.subplots(2, len(envs), figsize=(max(5.0, 4.5 * len(envs)), 6.4), squeeze=False)
        figure.suptitle(title)
        return figure, axes

    measures = (("expert_surpassing_rate", "P_E (%)"), ("normalized_return", "test mean / expert mean"))

    def save(figure, name):
        figure.tight_layout()
        figure.savefig(os.path.join(out, name), dpi=110)
        plt.close(figure)
        written.append(name)

    def expert_policy_line(axis, env_id, key) -> bool:  # the expert policy's own test (summarize's row), if there is one
        yardstick = next((r[key] for r in rows if r["env_id"] == env_id and r["config"] == EXPERT_POLICY_ROW), None)
        if yardstick is not None:
            axis.axhline(yardstick, color="gray", linestyle=":", linewidth=1.2, label="expert policy (test)")
        return yardstick is not None

    def expert_line(axis, env_id):
        expert = next(r["expert_mean_return"] for r in runs if r["env_id"] == env_id)
        axis.axhline(expert, color="black", linestyle="--", linewidth=1, label="expert mean (R̄_e)")
        expert_policy_line(axis, env_id, "mean_return")
        low, high = axis.get_ylim()  # autoscaling can put the expert line on the frame itself
        axis.set_ylim(low, max(high, expert + 0.05 * (high - low)))

    # training reward curves: mean +- SD over seeds against the training episode
    figure, axes = panels(f"Training return (trailing mean of {window} episodes), mean ± SD over seeds")
    for axis, env_id in zip(axes, envs):
        for config in configs:
            series = [r["returns"] for r in runs if r["env_id"] == env_id and r["config"] == config and r["returns"]]
            if not series:
                continue
            length = min(len(s) for s in series)
            curves = np.stack([_smoothed(s, window)[:length] for s in series])
            episodes = np.arange(1, length + 1)
            axis.plot(episodes, curves.mean(0), color=colors[config], label=f"{config} (n={len(series)})")
            axis.fill_between(episodes, curves.mean(0) - curves.std(0), curves.mean(0) + curves.std(0), color=colors[config], alpha=0.2)
        expert_line(axis, env_id)
        axis.set(title=env_id, xlabel="episode", ylabel="episodic return")
        axis.legend(fontsize=7)
    save(figure, "reward_curves.png")

    # the training return (smoothed as above), the periodic test return, w and the controller's imitation
    # gap against env steps: mean +- SD over seeds, on the steps all seeds reached. Against env steps, runs
    # whose episodes differ in length (a falling Hopper, PPO's rollouts) line up where the episode axis cannot.
    for keys, name, title, ylabel in ((("steps", "returns"), "reward_curves_steps.png", f"Training return (trailing mean of {window} episodes)", "episodic return"),
                                      (("eval_steps", "eval_returns"), "test_return.png", "Deterministic test return (--eval-every)", "test return"),
                                      (("steps", "weights"), "exploration_weight.png", "Exploration weight w", "w"),
                                      (("gap_steps", "gaps"), "imitation_gap.png", "The controller's imitation gap Γ", "Γ")):  # fmt: skip
        if not any(r[keys[0]] for r in runs):
            continue
        figure, axes = panels(f"{title} against env steps, mean ± SD over seeds")
        for axis, env_id in zip(axes, envs):
            if not any(r[keys[0]] for r in runs if r["env_id"] == env_id):  # e.g. no controller trace for this env
                axis.text(0.5, 0.5, "not in these runs", ha="center", va="center", transform=axis.transAxes, color="gray")
                axis.set(title=env_id, xlabel="env steps", ylabel=ylabel)
                axis.xaxis.set_major_formatter(steps_ticks)
                continue
            for config in configs:
                series = [(np.asarray(r[keys[0]], dtype=np.float64), _smoothed(r[keys[1]], window) if keys[1] == "returns" else np.asarray(r[keys[1]], dtype=np.float64))
                          for r in runs if r["env_id"] == env_id and r["config"] == config and r[keys[0]]]  # fmt: skip
                if not series:
                    continue
                end = min(x[-1] for x, _ in series)
                grid = np.unique(np.concatenate([x[x <= end] for x, _ in series]))
                if grid.size > 400:
                    grid = np.linspace(grid[0], end, 400)
                curves = np.stack([np.interp(grid, x, y) for x, y in series])
                axis.plot(grid, curves.mean(0), color=colors[config], marker="o" if grid.size < 30 else None, markersize=3,
                          label=f"{config} (n={len(series)})")  # fmt: skip
                axis.fill_between(grid, curves.mean(0) - curves.std(0), curves.mean(0) + curves.std(0), color=colors[config], alpha=0.2)
            if keys[1] in ("returns", "eval_returns"):
                expert_line(axis, env_id)
            thresholds = sorted({r["gap_threshold"] for r in runs if r["env_id"] == env_id and r["gaps"] and r["gap_threshold"] is not None})
            if keys[1] == "gaps" and thresholds:  # below Γ* the gap controller lowers w whatever the progress
                for threshold in thresholds:
                    axis.axhline(threshold, color="black", linestyle="--", linewidth=1)
                axis.plot([], [], color="black", linestyle="--", linewidth=1, label="Γ* (gap controller)")
            axis.set(title=env_id, xlabel="env steps", ylabel=ylabel)
            axis.xaxis.set_major_formatter(steps_ticks)
            axis.legend(fontsize=7)
        save(figure, name)

    # P_E and the normalised return against alpha (Fig. 3), where an env's runs try more than one alpha > 0
    by_alpha = {env_id: sorted((r for r in rows if r["env_id"] == env_id and r["alpha"] is not None and r["alpha"] > 0),
                               key=lambda r: r["alpha"]) for env_id in envs}  # fmt: skip
    if any(len({r["alpha"] for r in points}) > 1 for points in by_alpha.values()):
        figure, axes = two_rows("Against α, mean ± SD over seeds")
        for column, env_id in enumerate(envs):
            points = by_alpha[env_id]
            for row_index, (key, label) in enumerate(measures):
                axis = axes[row_index][column]
                if points:
                    axis.errorbar([r["alpha"] for r in points], [r[key] for r in points], yerr=[r[f"{key}_sd"] for r in points],
                                  marker="o", capsize=3, label="learner")  # fmt: skip
                    for r in points:  # the seeds behind each point, which may differ between points
                        axis.annotate(f"n={r['n']}", (r["alpha"], r[key]), textcoords="offset points", xytext=(4, 4), fontsize=7)
                shown = expert_policy_line(axis, env_id, key)
                if row_index == 0:
                    axis.set_ylim(0, 100)
                    if shown:
                        axis.legend(fontsize=7)
                else:  # R̄_e itself, on an axis from 0: autoscaled, a spread of 2 % fills the panel
                    axis.axhline(1.0, color="black", linestyle="--", linewidth=1, label="expert mean (R̄_e)")
                    axis.set_ylim(0, max(1.05, axis.get_ylim()[1]))
                    axis.legend(fontsize=7, loc="lower right")
                axis.set(title=env_id if row_index == 0 else "", xlabel="α", ylabel=label, xscale="log")
        save(figure, "pe_vs_alpha.png")

    # the ablation: P_E and the normalised return per configuration
    figure, axes = two_rows("Configurations compared, mean ± SD over seeds")
    for column, env_id in enumerate(envs):
        present = [r for r in rows if r["env_id"] == env_id]
        for row_index, (key, label) in enumerate(measures):
            axis = axes[row_index][column]
            axis.bar(range(len(present)), [r[key] for r in present], yerr=[r[f"{key}_sd"] for r in present], capsize=3,
                     color=[colors[r["config"]] for r in present])  # fmt: skip
            axis.set_xticks(range(len(present)), [r["config"] for r in present], rotation=30, ha="right", fontsize=7)
            axis.set(title=env_id if row_index == 0 else "", ylabel=label)
            if row_index == 0:
                axis.set_ylim(0, 100)
    save(figure, "ablation.png")
    return written


def report(args: ReportArgs) -> tuple[list[str], list[str]]:
    if args.window < 1:
        raise InputError("--window must be >= 1")
    runs, skipped = collect_runs(args.runs)
    try:
        os.makedirs(args.out, exist_ok=True)
    except OSError as error:
        raise InputError(f"--out {args.out}: cannot make the folder ({error.strerror or error})") from None
    rows = summarize(runs, args.window)
    written = write_tables(rows, args.out) + write_time_to_expert(runs, args.out, args.window) + write_periodic_tests(runs, args.out)
    written += plot_report(runs, rows, args.out, args.window)
    return written, skipped
