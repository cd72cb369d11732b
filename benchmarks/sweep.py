"""Sweeps: envs x configurations x seeds at one budget, on this machine or on a SLURM cluster.

Each run is a job in its own folder, `<results>/<env-id>/<config>/seed_<seed>/`, holding the script's
`runs/<run_name>/` and a `log.txt`. A job whose run has its `eval.json` is finished and skipped, and a
job with a checkpoint continues with `--resume`, so rerunning the same command resumes the sweep.

    python benchmarks/sweep.py --preset table2 --seeds 10 --total-episodes 2000            # this machine
    python benchmarks/sweep.py --preset ablation --cluster slurm --slurm-partition cpu      # a SLURM cluster
    python benchmarks/sweep.py --preset table2 --seeds 10 --status                          # how far each job got
    python benchmarks/sweep.py --preset beyond --seeds 3 --total-timesteps 300000          # weaker and scarcer experts
    python evaluate.py report --runs results/sweep --out results/report
"""

from __future__ import annotations

import csv
import glob
import json
import os
import shlex
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field
from typing import Literal, Optional

import tyro

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ENVS = ["Hopper-v5", "HalfCheetah-v5", "Walker2d-v5", "LunarLanderContinuous-v3"]
FIXED, ADAPTIVE, PPO = "td3_sac_gail_fixed.py", "td3_sac_gail_adaptive.py", "ppo_gail.py"

_BEYOND = {"plain": (FIXED, "--exploration-weight 0"), "fixed": (FIXED, ""), "adaptive": (ADAPTIVE, ""),
           "adaptive_paper": (ADAPTIVE, "--controller paper"),
           "sac_gail": (FIXED, "--target-noise 0 --exploration-noise 0 --policy-frequency 1 --exploration-weight 0")}

# name -> (script, flags). The paper's tables and figures as named presets.
CONFIGS = {
    "plain": (FIXED, "--exploration-weight 0"),
    "fixed": (FIXED, ""),
    "adaptive": (ADAPTIVE, ""),
    "adaptive_paper": (ADAPTIVE, "--controller paper"),
    "adaptive_unbounded": (ADAPTIVE, "--max-weight-change inf"),
    "td3_gail": (FIXED, "--alpha 0 --exploration-weight 0"),
    "sac_gail": (FIXED, "--target-noise 0 --exploration-noise 0 --policy-frequency 1 --exploration-weight 0"),
    "ppo_gail": (PPO, ""),
    **{f"alpha_{alpha}": (FIXED, f"--alpha {alpha}") for alpha in ("1e-4", "5e-4", "1e-3", "5e-3", "1e-2")},
    # the task-default candidates (docs/algorithm.md §9), on validation seeds and their test stream
    "gail_absorbing": (FIXED, "--reward-type gail --absorbing-states True --test-stream validation"),
    "airl_absorbing": (FIXED, "--reward-type airl --absorbing-states True --test-stream validation"),
    "airl_plain": (FIXED, "--reward-type airl --absorbing-states False --test-stream validation"),
    # the controller candidates and their references (docs/algorithm.md §9), the same way
    "val_plain": (FIXED, "--exploration-weight 0 --test-stream validation"),
    "val_fixed": (FIXED, "--test-stream validation"),
    "val_gap": (ADAPTIVE, "--test-stream validation"),
    "val_gap_wmax02": (ADAPTIVE, "--max-weight 0.2 --test-stream validation"),
    "val_paper_wmax02": (ADAPTIVE, "--controller paper --max-weight 0.2 --test-stream validation"),
    # weaker and scarcer experts (docs/results.md): the medium sets, experts/<env-id>-medium.npz, and one
    # shipped trajectory kept every 20th step, as GAIL subsamples
    **{f"medium_{name}": (script, flags) for name, (script, flags) in _BEYOND.items()},
    **{f"scarce_{name}": (script, f"{flags} --expert-episodes 1 --expert-subsample 20".strip())
       for name, (script, flags) in _BEYOND.items() if name != "sac_gail"},
}
# the experts set a configuration reads, where it is not the shipped one: experts/<env-id>-<set>.npz
EXPERT_SETS = {f"medium_{name}": "medium" for name in _BEYOND}
# the environments a configuration runs on, where it is not every one the sweep is given
ONLY_ON = {**{f"medium_{name}": ("Hopper-v5", "HalfCheetah-v5") for name in _BEYOND},
           **{f"scarce_{name}": ("Hopper-v5",) for name in _BEYOND if name != "sac_gail"}}
PRESETS = {
    # Table II: P_E of the paper's five methods (adaptive_paper is its rule; adaptive, this project's gap rule)
    "table2": ["ppo_gail", "td3_gail", "sac_gail", "fixed", "adaptive_paper", "adaptive"],
    "alpha": [f"alpha_{alpha}" for alpha in ("1e-4", "5e-4", "1e-3", "5e-3", "1e-2")],  # Fig. 3
    "ablation": ["plain", "fixed", "adaptive_unbounded", "adaptive"],  # Table III, with plain TD3-SAC-GAIL (w = 0) added
    "task_defaults": ["gail_absorbing", "airl_absorbing", "airl_plain"],  # with --first-seed 101, 150k steps
    "controllers": ["val_plain", "val_fixed", "val_gap", "val_gap_wmax02", "val_paper_wmax02"],  # --first-seed 101, 300k
    "beyond": [name for name in CONFIGS if name.startswith(("medium_", "scarce_"))],  # --seeds 3, 300k: 42 runs
}


@dataclass
class Args:
    preset: Optional[Literal["table2", "alpha", "ablation", "task_defaults", "controllers", "beyond"]] = None
    """a named set of configurations (table2, alpha, ablation, task_defaults, controllers, beyond)"""
    configs: list[str] = field(default_factory=list)
    """configurations by name (see CONFIGS), or custom ones as NAME=SCRIPT FLAGS..."""
    envs: list[str] = field(default_factory=lambda: list(ENVS))
    """the environments"""
    seeds: int = 10
    """number of seeds per env and configuration"""
    first_seed: int = 1
    """seeds are first_seed, first_seed + 1, ..."""
    total_timesteps: int = 0
    """budget in env steps (0: the script's default, unless total_episodes is set)"""
    total_episodes: int = 0
    """budget in episodes (the paper: 2000)"""
    eval_episodes: int = 100
    """test episodes per run"""
    extra: str = ""
    """flags added to every run, in one string"""
    experts_dir: Optional[str] = None
    """where <env-id>.npz are; unset: the experts/ folder shipped beside the scripts"""
    results: str = "results/sweep"
    """the results folder: one sub-folder per job"""
    workers: int = 2
    """jobs run at once on this machine, one torch thread each"""
    cluster: Literal["none", "local", "slurm"] = "none"
    """none: subprocesses here; slurm: submitit jobs on a SLURM cluster; local: submitit's local executor"""
    slurm_partition: Optional[str] = None
    """SLURM partition"""
    slurm_time_min: int = 24 * 60
    """SLURM time limit per job, minutes"""
    slurm_mem_gb: int = 4
    """SLURM memory per job"""
    slurm_cpus_per_task: int = 1
    """SLURM CPUs per job (and torch threads)"""
    dry_run: bool = False
    """print the jobs and exit"""
    status: bool = False
    """print how far each job got (its run's files) and exit"""


@dataclass
class Job:
    env_id: str
    config: str
    seed: int
    folder: str
    command: list[str]
    expert_path: str


def resolve_configs(args: Args) -> dict[str, tuple[str, str]]:
    names = (PRESETS[args.preset] if args.preset else []) + list(args.configs)
    if not names:
        raise SystemExit("error: give --preset or --configs")
    configs = {}
    for name in names:
        if "=" in name:  # custom: NAME=SCRIPT FLAGS
            name, spec = name.split("=", 1)
            script, _, flags = spec.strip().partition(" ")
            if script not in (FIXED, ADAPTIVE, PPO):
                raise SystemExit(f"error: --configs {name}: the script must be {FIXED}, {ADAPTIVE} or {PPO}, not {script!r}")
            configs[name] = (script, flags)
        elif name in CONFIGS:
            configs[name] = CONFIGS[name]
        else:
            raise SystemExit(f"error: --configs: unknown configuration {name!r}; known: {', '.join(CONFIGS)}")
    return configs


def finished(folder: str) -> bool:
    return bool(glob.glob(os.path.join(folder, "runs", "*", "eval.json")))


def _last_row(path: str) -> Optional[dict]:
    """The last row of a run's CSV log, or None where the file is absent or has no rows yet."""
    if not os.path.isfile(path):
        return None
    with open(path, newline="") as file:
        rows = list(csv.DictReader(file))
    return rows[-1] if rows else None


def job_status(job: Job, now: float) -> str:
    """Where a job stands, read from its run folder: its final test, or its last step and periodic test,
    and how long ago its log was written (a run that stopped long ago needs the sweep rerun)."""
    configs = sorted(glob.glob(os.path.join(job.folder, "runs", "*", "config.json")))
    if not configs:
        return "not started"
    run_dir = os.path.dirname(configs[-1])
    try:
        if os.path.isfile(os.path.join(run_dir, "eval.json")):
            with open(os.path.join(run_dir, "eval.json")) as file:
                result = json.load(file)
            return (f"finished: test {result['mean_return']:.1f} ± {result['reward_sd']:.1f} over {result['episodes']} episodes, "
                    f"{100 * result['normalized_return']:.1f} % of R_e, P_E {result['expert_surpassing_rate']:.0f} %")  # fmt: skip
        with open(configs[-1]) as file:
            config = json.load(file)
        episode = _last_row(os.path.join(run_dir, "episodes.csv"))
        test = _last_row(os.path.join(run_dir, "evals.csv"))
        step, episodes = (int(episode["global_step"]), int(episode["episode"])) if episode else (0, 0)
        if config.get("total_episodes"):
            text = f"episode {episodes}/{config['total_episodes']} ({100 * episodes / config['total_episodes']:.0f} %), step {step}"
        else:
            text = f"step {step}/{config['total_timesteps']} ({100 * step / config['total_timesteps']:.0f} %)"
        if test:
            text += f", last test {float(test['mean_return']):.1f} at step {test['global_step']}"
    except (OSError, ValueError, KeyError, TypeError, ZeroDivisionError, csv.Error) as error:
        return f"unreadable ({type(error).__name__}: {error})"
    if not os.path.isfile(os.path.join(run_dir, "checkpoint.pt")):
        text += ", no checkpoint yet"
    written = max(os.path.getmtime(path) for path in glob.glob(os.path.join(run_dir, "*")))
    return text + f", written {(now - written) / 60:.0f} min ago"


def make_jobs(args: Args) -> list[Job]:
    threads = args.slurm_cpus_per_task if args.cluster == "slurm" else 1
    budget = []
    if args.total_timesteps:
        budget += ["--total-timesteps", str(args.total_timesteps)]
    if args.total_episodes:
        budget += ["--total-episodes", str(args.total_episodes)]
    jobs = []
    for env_id in args.envs:
        for name, (script, flags) in resolve_configs(args).items():
            if env_id not in ONLY_ON.get(name, (env_id,)):
                continue
            experts = f"{env_id}-{EXPERT_SETS[name]}" if name in EXPERT_SETS else env_id
            expert_path = os.path.abspath(os.path.join(args.experts_dir or os.path.join(ROOT, "experts"), f"{experts}.npz"))
            for seed in range(args.first_seed, args.first_seed + args.seeds):
                folder = os.path.abspath(os.path.join(args.results, env_id, name, f"seed_{seed}"))
                checkpoints = sorted(glob.glob(os.path.join(folder, "runs", "*", "checkpoint.pt")))
                if checkpoints:  # an interrupted run continues where it stopped
                    run_flags = ["--resume", os.path.dirname(checkpoints[-1])]
                else:
                    run_flags = ["--env-id", env_id, "--seed", str(seed), "--exp-name", name, "--expert-path", expert_path,
                                 "--eval-episodes", str(args.eval_episodes), *budget, *shlex.split(flags),
                                 *shlex.split(args.extra)]  # fmt: skip
                command = [sys.executable, os.path.join(ROOT, script), *run_flags, "--torch-threads", str(threads)]
                jobs.append(Job(env_id, name, seed, folder, command, expert_path))
    return jobs


def run_job(job: Job) -> int:
    """Run one job's command in its folder, its output going to log.txt. Returns the exit code."""
    os.makedirs(job.folder, exist_ok=True)
    with open(os.path.join(job.folder, "log.txt"), "a") as log:
        log.write(f"$ {shlex.join(job.command)}\n")
        log.flush()
        return subprocess.run(job.command, cwd=job.folder, stdout=log, stderr=subprocess.STDOUT).returncode


def main(args: Args) -> None:
    jobs = make_jobs(args)
    if args.status:
        now = time.time()
        for job in jobs:
            print(f"[{job.env_id} {job.config} seed {job.seed}] {job_status(job, now)}")
        return
    todo = [job for job in jobs if not finished(job.folder)]
    print(f"{len(jobs)} jobs: {len(jobs) - len(todo)} finished and skipped, {len(todo)} to run -> {args.results}", flush=True)
    if args.dry_run:
        for job in todo:
            print(f"[{job.env_id} {job.config} seed {job.seed}] (cd {job.folder} && {shlex.join(job.command)})")
        return
    if not todo:
        return
    missing = sorted({job.expert_path for job in todo if not os.path.isfile(job.expert_path)})
    if missing:  # before any job starts, not once per job in its log
        raise SystemExit(f"error: no experts file {', '.join(missing)}; docs/experts.md says how each set is made")
    started, failed = time.time(), []
    if args.cluster == "none":
        with ThreadPoolExecutor(max_workers=args.workers) as pool:
            futures = {pool.submit(run_job, job): job for job in todo}
            for done, future in enumerate(as_completed(futures), 1):
                job, code = futures[future], future.result()
                if code != 0:
                    failed.append(job)
                status = "ok" if code == 0 else f"FAILED (exit {code}, see {job.folder}/log.txt)"
                print(f"[{done}/{len(todo)} | {time.time() - started:.0f}s] {job.env_id} {job.config} seed {job.seed}: {status}", flush=True)
    else:
        import submitit

        executor = submitit.AutoExecutor(folder=os.path.join(args.results, "submitit"), cluster=args.cluster)
        if args.cluster == "slurm":
            executor.update_parameters(slurm_partition=args.slurm_partition, timeout_min=args.slurm_time_min,
                                       mem_gb=args.slurm_mem_gb, cpus_per_task=args.slurm_cpus_per_task)  # fmt: skip
        else:
            executor.update_parameters(timeout_min=args.slurm_time_min)
        # each job is a shell command (picklable, unlike a function of this __main__), logging to its log.txt
        submitted = []
        for job in todo:
            os.makedirs(job.folder, exist_ok=True)
            command = f"{shlex.join(job.command)} >> log.txt 2>&1"
            submitted.append((job, executor.submit(submitit.helpers.CommandFunction(["bash", "-c", command], cwd=job.folder, verbose=False))))
        print(f"submitted {len(submitted)} jobs ({args.cluster}); submitit's logs are in {args.results}/submitit", flush=True)
        for done, (job, handle) in enumerate(submitted, 1):
            try:
                handle.result()
                status = "ok"
            except Exception as error:  # submitit raises when the command exits non-zero or the job dies
                failed.append(job)
                status = f"FAILED ({type(error).__name__}, see {job.folder}/log.txt)"
            print(f"[{done}/{len(submitted)}] {job.env_id} {job.config} seed {job.seed}: {status}", flush=True)
    if failed:
        print(f"{len(failed)} of {len(todo)} jobs failed; rerun the same command to retry them", file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main(tyro.cli(Args))
