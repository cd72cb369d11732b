"""benchmarks/sweep.py and `evaluate.py report` on tiny runs."""

import csv
import filecmp
import glob
import json
import os
import shutil
import sys

from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import ROOT, assert_input_error, only_run, run_script

import evaluate
import common.report
from common.report import (CONFIG_COLORS, ReportArgs, collect_runs, config_colors, config_order, report,
                           write_periodic_tests, write_summary)
from common.metrics import convergence_episode, expert_surpassing_rate, reward_sd

sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
from collect_results import controller_trace  # noqa: E402
import snapshot_tests  # noqa: E402

CONFIGS = ["fixed", "adaptive=td3_sac_gail_adaptive.py --adapt-window 50"]
TINY = ["--envs", "Hopper-v5", "--total-timesteps", 300, "--eval-episodes", 3, "--extra=--learning-starts 100 --batch-size 64"]


@pytest.fixture(scope="module")
def sweep(tiny_experts, tmp_path_factory):
    experts = tiny_experts("Hopper-v5") / "experts"
    folder = tmp_path_factory.mktemp("sweep")
    flags = ["--configs", *CONFIGS, "--seeds", 2, "--experts-dir", experts, "--results", "results", *TINY]
    first = run_script(folder, "benchmarks/sweep.py", *flags)
    return folder, flags, first


def eval_files(folder):
    return sorted((folder / "results").glob("Hopper-v5/*/seed_*/runs/*/eval.json"))


def test_sweep_runs_every_job_and_resumes_without_redoing_them(sweep):
    folder, flags, first = sweep
    assert "4 jobs: 0 finished and skipped, 4 to run" in first.stdout
    files = eval_files(folder)
    assert len(files) == 4
    assert {f.parts[-5] for f in files} == {"fixed", "adaptive"}
    mtimes = [f.stat().st_mtime_ns for f in files]
    again = run_script(folder, "benchmarks/sweep.py", *flags)
    assert "4 jobs: 4 finished and skipped, 0 to run" in again.stdout
    assert [f.stat().st_mtime_ns for f in eval_files(folder)] == mtimes


def test_the_beyond_preset_reads_the_medium_sets_and_one_subsampled_trajectory(tmp_path):
    """42 jobs at 3 seeds: 5 configurations on the medium sets of Hopper and HalfCheetah, 4 on one shipped Hopper episode."""
    import sweep as sweep_script

    jobs = sweep_script.make_jobs(sweep_script.Args(preset="beyond", seeds=3, results=str(tmp_path)))
    assert len(jobs) == 42
    medium = [job for job in jobs if job.config.startswith("medium_")]
    scarce = [job for job in jobs if job.config.startswith("scarce_")]
    assert len(medium) == 30 and {job.env_id for job in medium} == {"Hopper-v5", "HalfCheetah-v5"}
    assert len(scarce) == 12 and {job.env_id for job in scarce} == {"Hopper-v5"}
    for job in medium:
        assert os.path.basename(job.expert_path) == f"{job.env_id}-medium.npz"
        assert "--expert-subsample" not in job.command
    for job in scarce:
        assert os.path.basename(job.expert_path) == "Hopper-v5.npz"
        flags = " ".join(job.command)
        assert "--expert-episodes 1" in flags and "--expert-subsample 20" in flags
    paper = next(job for job in scarce if job.config == "scarce_adaptive_paper")
    assert "--controller paper" in " ".join(paper.command)
    flags = ("--preset", "beyond", "--seeds", 1, "--experts-dir", tmp_path, "--results", "r")
    result = run_script(tmp_path, "benchmarks/sweep.py", *flags, check=False)
    assert result.returncode != 0 and "no experts file" in result.stderr and "Hopper-v5-medium.npz" in result.stderr


def test_sweep_status_says_how_far_each_job_got(sweep, tmp_path):
    folder, flags, _ = sweep
    shutil.copytree(folder / "results", tmp_path / "results")
    jobs = tmp_path / "results" / "Hopper-v5"
    finished = json.loads(next((jobs / "fixed" / "seed_1").glob("runs/*/eval.json")).read_text())
    next((jobs / "fixed" / "seed_2").glob("runs/*/eval.json")).unlink()  # as if stopped before its test
    with open(next((jobs / "fixed" / "seed_2").glob("runs/*/episodes.csv")), newline="") as file:
        last_step = list(csv.DictReader(file))[-1]["global_step"]
    shutil.rmtree(jobs / "adaptive" / "seed_2")
    result = run_script(tmp_path, "benchmarks/sweep.py", *flags, "--status")
    lines = {line.split("] ")[0] + "]": line.split("] ")[1] for line in result.stdout.splitlines()}
    assert lines["[Hopper-v5 fixed seed 1]"].startswith(f"finished: test {finished['mean_return']:.1f} ± {finished['reward_sd']:.1f}")
    assert lines["[Hopper-v5 fixed seed 2]"].startswith(f"step {last_step}/300 ({100 * int(last_step) / 300:.0f} %)")
    assert lines["[Hopper-v5 adaptive seed 1]"].startswith("finished")
    assert lines["[Hopper-v5 adaptive seed 2]"] == "not started"
    assert not (jobs / "adaptive" / "seed_2").exists()  # --status only reads


def test_sweep_status_names_an_unreadable_run_instead_of_failing(tmp_path):
    run = tmp_path / "results" / "Hopper-v5" / "fixed" / "seed_1" / "runs" / "Hopper-v5__fixed__1__0"
    run.mkdir(parents=True)
    (run / "config.json").write_text('{"total_timesteps": 300}')
    (run / "episodes.csv").write_text("episode,global_step\n1,not-a-step\n")
    result = run_script(tmp_path, "benchmarks/sweep.py", "--configs", "fixed", "adaptive", "--seeds", 1, "--envs", "Hopper-v5",
                        "--results", "results", "--status")  # fmt: skip
    assert result.stdout.splitlines() == ["[Hopper-v5 fixed seed 1] unreadable (ValueError: invalid literal for int() with base 10: 'not-a-step')",
                                          "[Hopper-v5 adaptive seed 1] not started"]  # fmt: skip


def test_sweep_through_the_submitit_local_executor(tiny_experts, tmp_path):
    experts = tiny_experts("Hopper-v5") / "experts"
    result = run_script(tmp_path, "benchmarks/sweep.py", "--configs", "fixed", "--seeds", 1, "--experts-dir", experts,
                        "--results", "results", "--cluster", "local", *TINY)  # fmt: skip
    assert "submitted 1 jobs (local)" in result.stdout and "fixed seed 1: ok" in result.stdout
    assert len(eval_files(tmp_path)) == 1


def test_sweep_reports_a_failed_job(tmp_path):
    """The experts file exists, so the sweep starts the job, and the job fails on reading it."""
    (tmp_path / "Hopper-v5.npz").write_bytes(b"not an npz")
    result = run_script(tmp_path, "benchmarks/sweep.py", "--configs", "fixed", "--seeds", 1, "--experts-dir", tmp_path,
                        "--results", "results", *TINY, check=False)
    assert result.returncode == 1 and "FAILED" in result.stdout
    log = (tmp_path / "results" / "Hopper-v5" / "fixed" / "seed_1" / "log.txt").read_text()
    assert "Hopper-v5.npz: cannot read experts file" in log


def test_report_recomputes_every_table_and_draws_every_plot(sweep):
    folder, _, _ = sweep
    result = run_script(folder, "evaluate.py", "report", "--runs", "results", "--out", "report", "--window", 5)
    out = folder / "report"
    for name in ("summary.md", "summary.csv", "table2_expert_surpassing.md", "table2_expert_surpassing.csv", "table2_test_return.md",
                 "table2_test_return.csv", "time_to_expert.md", "time_to_expert.csv", "training_return_by_config.png",
                 "exploration_weight_per_seed.png", "normalised_return_by_config.png"):  # fmt: skip
        assert (out / name).stat().st_size > 0, name
    assert (out / "training_return_by_config.png").read_bytes()[:4] == b"\x89PNG"
    assert "0 run(s) skipped" in result.stdout
    random_return = json.loads((Path(ROOT) / "experts" / "Hopper-v5.json").read_text())["random_return"]  # R_random
    with open(out / "summary.csv") as file:
        rows = {row["config"]: row for row in csv.DictReader(file)}
    assert set(rows) == {"fixed", "adaptive"}
    for config, row in rows.items():
        runs = sorted((folder / "results" / "Hopper-v5" / config).glob("seed_*/runs/*"))
        reports = [json.loads((run / "eval.json").read_text()) for run in runs]
        means = [np.mean(r["returns"]) for r in reports]
        rates = [expert_surpassing_rate(r["returns"], r["expert_mean_return"]) for r in reports]
        sds = [reward_sd(r["returns"]) for r in reports]
        assert int(row["n"]) == 2
        assert float(row["mean_return"]) == pytest.approx(np.mean(means))
        assert float(row["mean_return_sd"]) == pytest.approx(np.std(means))
        assert float(row["expert_surpassing_rate"]) == pytest.approx(np.mean(rates))
        assert float(row["reward_sd"]) == pytest.approx(np.mean(sds))
        scores = [(m - random_return) / (r["expert_mean_return"] - random_return) for m, r in zip(means, reports)]
        assert float(row["normalized_return"]) == pytest.approx(np.mean(scores))
        convergence = []
        for run in runs:
            with open(run / "episodes.csv") as file:
                returns = [float(r["return"]) for r in csv.DictReader(file)]
            convergence.append(convergence_episode(returns, 5))
        defined = [c for c in convergence if c is not None]
        assert int(row["n_converged"]) == len(defined)
        if defined:
            assert float(row["convergence_episode"]) == pytest.approx(np.mean(defined))
    table2 = (out / "table2_expert_surpassing.md").read_text()
    assert "| Hopper-v5 |" in table2 and "(n=2)" in table2
    returns = (out / "table2_test_return.md").read_text().splitlines()
    assert returns[2] == "| env | fixed | adaptive |"
    for config in ("adaptive", "fixed"):
        row = rows[config]
        cell = f"{float(row['mean_return']):.1f} ± {float(row['mean_return_sd']):.1f} ({100 * float(row['normalized_return']):.1f} %, n=2)"
        assert cell in returns[4], (cell, returns[4])


def test_collect_writes_the_controller_trace_and_the_report_plots_the_gap(sweep, tmp_path):
    folder, _, _ = sweep
    run_script(folder, "benchmarks/collect_results.py", "--source", "results", "--dest", tmp_path / "collected")
    traces = sorted((tmp_path / "collected").glob("Hopper-v5/*/seed_*/runs/*/controller.csv"))
    assert {t.parts[-5] for t in traces} == {"adaptive"} and len(traces) == 2  # the fixed script has no controller
    assert not list((tmp_path / "collected").rglob("events.out.tfevents.*"))
    edited = sorted((tmp_path / "collected").glob("Hopper-v5/fixed/seed_1/runs/*/eval.json"))[0]
    edited.write_text(edited.read_text().replace("{", '{"edited": 1, ', 1))  # as if re-evaluated here only
    again = run_script(folder, "benchmarks/collect_results.py", "--source", "results", "--dest", tmp_path / "collected")
    assert again.stdout.count("replaced") == 1 and str(edited) in again.stdout
    assert '"edited"' not in edited.read_text()  # the sweep's copy wins
    with open(traces[0], newline="") as file:
        rows = list(csv.DictReader(file))
    # --adapt-window 50 after --learning-starts 100: an update every 50 steps once 2K transitions exist
    assert [int(r["global_step"]) for r in rows] == [200, 250, 300]
    assert all(float(r["imitation_gap"]) >= 0 and 0 <= float(r["exploration_weight"]) <= 0.5 for r in rows)
    result = run_script(tmp_path, "evaluate.py", "report", "--runs", tmp_path / "collected", "--out", tmp_path / "out", "--window", 5)
    assert "imitation_gap_per_seed.png" in result.stdout
    assert (tmp_path / "out" / "imitation_gap_per_seed.png").read_bytes()[:4] == b"\x89PNG"
    traces[0].write_text("global_step,progress\n200,oops\n")
    result = run_script(tmp_path, "evaluate.py", "report", "--runs", tmp_path / "collected", "--out", tmp_path / "out")
    assert "1 run(s) skipped" in result.stdout and "controller.csv: unreadable" in result.stdout


def test_the_controller_trace_of_a_resumed_run_keeps_the_later_segment(tmp_path):
    # a resumed run writes one event file per segment; steps logged again after the resume replace the first
    from torch.utils.tensorboard import SummaryWriter

    run_dir = tmp_path / "run"
    run_dir.mkdir()
    for start, steps, value in ((1000, (1000, 2000, 3000), 0.1), (2000, (2000, 3000, 4000), 0.2)):
        writer = SummaryWriter(log_dir=str(tmp_path / f"segment_{start}"))
        for step in steps:
            for tag in ("adapt/progress", "adapt/signal", "adapt/gap", "adapt/exploration_weight"):
                writer.add_scalar(tag, value, step)
        writer.close()
        (written,) = (tmp_path / f"segment_{start}").iterdir()
        written.rename(run_dir / f"events.out.tfevents.{start}.host")  # named by the segment's start, as tensorboard does
    rows = controller_trace(str(run_dir))
    assert [r["global_step"] for r in rows] == [1000, 2000, 3000, 4000]
    assert [r["imitation_gap"] for r in rows] == pytest.approx([0.1, 0.2, 0.2, 0.2])


def test_report_counts_a_run_missing_its_eval(sweep, tmp_path):
    folder, _, _ = sweep
    (run_dir,) = (folder / "results" / "Hopper-v5" / "fixed" / "seed_1" / "runs").glob("*")
    copy = tmp_path / "runs" / "unfinished"
    copy.mkdir(parents=True)
    for name in ("config.json", "episodes.csv"):
        (copy / name).write_bytes((run_dir / name).read_bytes())
    complete = tmp_path / "runs" / "complete"
    complete.mkdir()
    for name in ("config.json", "episodes.csv", "eval.json"):
        (complete / name).write_bytes((run_dir / name).read_bytes())
    result = run_script(tmp_path, "evaluate.py", "report", "--runs", tmp_path / "runs", "--out", tmp_path / "out")
    assert "skipped:" in result.stdout and "unfinished: no eval.json" in result.stdout
    assert "1 run(s) skipped" in result.stdout


def test_report_on_an_empty_or_foreign_folder(tmp_path):
    (tmp_path / "empty").mkdir()
    result = run_script(tmp_path, "evaluate.py", "report", "--runs", "empty", "--out", "out", check=False)
    assert_input_error(result, "--runs empty", "no runs found")
    foreign = tmp_path / "foreign" / "something"
    foreign.mkdir(parents=True)
    (foreign / "config.json").write_text('{"not": "ours"}')
    (foreign / "episodes.csv").write_text("a,b\n1,2\n")
    result = run_script(tmp_path, "evaluate.py", "report", "--runs", "foreign", "--out", "out", check=False)
    assert_input_error(result, "none of the 1 runs can be reported", "config.json")
    result = run_script(tmp_path, "evaluate.py", "report", "--runs", "missing", "--out", "out", check=False)
    assert_input_error(result, "not a folder")
    assert not (tmp_path / "out").exists()


def write_fake_run(folder, env_id, config, seed, alpha, test_returns, train_returns, adaptive=False):
    """A run folder as the GAIL scripts write it, with made-up numbers, to pin the report's arithmetic. R_e = 10;
    an adaptive run's config holds the controller's adaptation_rate, as the adaptive script's does."""
    folder.mkdir(parents=True)
    config_json = {"env_id": env_id, "exp_name": config, "seed": seed, "alpha": alpha}
    if adaptive:
        config_json["adaptation_rate"] = 0.05
    (folder / "config.json").write_text(json.dumps(config_json))
    with open(folder / "episodes.csv", "w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(["episode", "global_step", "return", "length", "exploration_weight"])
        writer.writerows([i + 1, 100 * (i + 1), r, 100, 0.1 + 0.001 * i] for i, r in enumerate(train_returns))
    (folder / "eval.json").write_text(json.dumps({"returns": test_returns, "expert_mean_return": 10.0}))


def figures_drawn(runs, experts, out):
    """What each figure of the report of `runs` draws: per visible panel its title and its lines' labels,
    colours and data (a seed's thin line has matplotlib's unlabelled "_child" label)."""
    drawn, save = {}, common.report._save

    def recording_save(plt, figure, folder, name, **kwargs):
        drawn[name] = [{"title": axis.get_title(),
                        "lines": [{"label": line.get_label(), "color": line.get_color(), "x": line.get_xdata(),
                                   "y": line.get_ydata()} for line in axis.get_lines()]}
                       for axis in figure.axes if axis.get_visible()]  # fmt: skip
        return save(plt, figure, folder, name, **kwargs)

    common.report._save = recording_save
    try:
        report(ReportArgs(runs=str(runs), out=str(out), experts_dir=str(experts)))
    finally:
        common.report._save = save
    return drawn


FAKE_RANDOM_RETURN = 2.0  # R_random of the fake experts: a return of 6 against R_e = 10 scores (6 - 2) / (10 - 2) = 0.5


def fake_experts(tmp_path, random_return=FAKE_RANDOM_RETURN):
    """An --experts-dir whose jsons give each env of the fake runs its R_random."""
    folder = tmp_path / "experts"
    folder.mkdir(exist_ok=True)
    for env_id in ("Hopper-v5", "Walker2d-v5"):
        meta = {"env_id": env_id, "expert_mean_return": 10.0, "random_return": random_return}
        (folder / f"{env_id}.json").write_text(json.dumps(meta))
    return folder


def test_report_by_hand_on_constructed_runs_with_an_alpha_sweep(tmp_path):
    runs = tmp_path / "runs"
    for alpha, test_returns in ((1e-4, [[5.0, 15.0], [11.0, 11.0]]), (1e-3, [[20.0, 30.0], [0.0, 10.0]])):
        for seed, returns in enumerate(test_returns, 1):
            write_fake_run(runs / f"a{alpha}_{seed}", "Hopper-v5", f"alpha_{alpha}", seed, alpha, returns,
                           [0.0] * 10 + [100.0] * 30)  # fmt: skip
    result = run_script(tmp_path, "evaluate.py", "report", "--runs", runs, "--out", tmp_path / "out", "--window", 5,
                        "--experts-dir", fake_experts(tmp_path))  # fmt: skip
    assert "normalised_return_vs_alpha.png" in result.stdout
    assert (tmp_path / "out" / "normalised_return_vs_alpha.png").stat().st_size > 0
    with open(tmp_path / "out" / "summary.csv") as file:
        rows = {row["config"]: row for row in csv.DictReader(file)}
    low = rows["alpha_0.0001"]
    # seed 1: P_E 50 (15 > 10, 5 is not), mean 10, SD 5; seed 2: P_E 100, mean 11, SD 0
    assert float(low["expert_surpassing_rate"]) == 75.0 and float(low["expert_surpassing_rate_sd"]) == 25.0
    assert float(low["mean_return"]) == 10.5 and float(low["mean_return_sd"]) == 0.5
    # normalised: seed 1 (10 - 2) / (10 - 2) = 1, seed 2 (11 - 2) / 8 = 1.125
    assert float(low["reward_sd"]) == 2.5
    assert float(low["normalized_return"]) == 1.0625 and float(low["normalized_return_sd"]) == 0.0625
    assert float(low["random_return"]) == FAKE_RANDOM_RETURN
    text = (tmp_path / "out" / "summary.md").read_text()
    assert "(R − R_random) / (R̄_e − R_random)" in text and "R_random = 2.0 (Hopper-v5)" in text
    assert "| 10.5 ± 0.5 (106.2 %, n=2) |" in (tmp_path / "out" / "table2_test_return.md").read_text()
    # the training curve steps from 0 to 100 after episode 10: with W = 5 it converges at episode 15
    assert float(low["convergence_episode"]) == 15.0 and int(low["n_converged"]) == 2
    high = rows["alpha_0.001"]
    assert float(high["expert_surpassing_rate"]) == 50.0 and float(high["mean_return"]) == 15.0


def test_the_alpha_plot_needs_two_alphas_above_zero_in_one_env(tmp_path):
    # Table II's mix: TD3-GAIL at alpha 0, fixed and adaptive at one alpha, PPO-GAIL with none: no alpha plot
    runs = tmp_path / "runs"
    for config, alpha in (("td3_gail", 0.0), ("fixed", 1e-3), ("adaptive", 1e-3), ("ppo_gail", None)):
        write_fake_run(runs / config, "Hopper-v5", config, 1, alpha, [5.0, 15.0], [0.0] * 10 + [100.0] * 30)
    write_fake_run(runs / "other_env", "Walker2d-v5", "alpha_1e-4", 1, 1e-4, [5.0, 15.0], [0.0] * 10 + [100.0] * 30)
    flags = ["--runs", runs, "--out", tmp_path / "out", "--window", 5, "--experts-dir", fake_experts(tmp_path)]
    result = run_script(tmp_path, "evaluate.py", "report", *flags)
    assert "normalised_return_by_config.png" in result.stdout and "_vs_alpha.png" not in result.stdout
    assert not list((tmp_path / "out").glob("*_vs_alpha.png"))
    write_fake_run(runs / "second_alpha", "Hopper-v5", "alpha_1e-2", 1, 1e-2, [5.0, 15.0], [0.0] * 10 + [100.0] * 30)
    result = run_script(tmp_path, "evaluate.py", "report", *flags)
    for name in ("normalised_return_vs_alpha.png", "expert_surpassing_vs_alpha.png"):  # 15 > R_e: P_E is 50 %
        assert name in result.stdout and (tmp_path / "out" / name).stat().st_size > 0


def test_a_figure_or_panel_of_a_p_e_of_0_everywhere_is_left_out(tmp_path):
    runs = tmp_path / "runs"
    for config, alpha, returns in (("fixed", 1e-3, [5.0, 9.0]), ("alpha_1e-2", 1e-2, [4.0, 6.0])):  # all below R_e = 10
        write_fake_run(runs / config, "Hopper-v5", config, 1, alpha, returns, [0.0] * 30)
    write_fake_run(runs / "walker", "Walker2d-v5", "fixed", 1, 1e-3, [5.0, 15.0], [0.0] * 30)  # P_E 50 %
    experts = fake_experts(tmp_path)
    written, _ = report(ReportArgs(runs=str(runs), out=str(tmp_path / "out"), experts_dir=str(experts)))
    assert "normalised_return_vs_alpha.png" in written and "expert_surpassing_vs_alpha.png" not in written
    assert "normalised_return_by_config.png" in written and "expert_surpassing_by_config.png" in written
    drawn = figures_drawn(runs, experts, tmp_path / "drawn")
    assert [axis["title"] for axis in drawn["expert_surpassing_by_config.png"]] == ["Walker2d-v5"]  # Hopper's P_E is 0
    shutil.rmtree(runs / "walker")
    written, _ = report(ReportArgs(runs=str(runs), out=str(tmp_path / "out2"), experts_dir=str(experts)))
    assert "expert_surpassing_by_config.png" not in written


def test_the_periodic_test_table_averages_the_seeds_at_the_steps_they_all_reached(tmp_path):
    runs = tmp_path / "runs"
    periodic = {("fixed", 1): [(50, 2.0), (100, 6.0)], ("fixed", 2): [(50, 4.0), (100, 10.0), (150, 12.0)],
                ("adaptive", 1): [(50, 1.0), (100, 9.0), (150, 11.0)]}  # fmt: skip
    for (config, seed), tests in periodic.items():
        write_fake_run(runs / f"{config}_{seed}", "Hopper-v5", config, seed, 1e-3, [5.0, 15.0], [0.0] * 30)
        with open(runs / f"{config}_{seed}" / "evals.csv", "w", newline="") as file:
            csv.writer(file).writerows([["global_step", "mean_return"], *tests])
    write_fake_run(runs / "no_periodic", "Walker2d-v5", "fixed", 1, 1e-3, [5.0, 15.0], [0.0] * 30)
    out = tmp_path / "out"
    out.mkdir()
    experts = str(fake_experts(tmp_path))
    written = write_periodic_tests(collect_runs(str(runs), experts)[0], str(out))
    assert written == ["periodic_tests.md", "periodic_tests.csv"]
    with open(out / "periodic_tests.csv") as file:
        rows = {(row["config"], int(row["global_step"])): row for row in csv.DictReader(file)}
    assert set(rows) == {("fixed", 50), ("fixed", 100), ("adaptive", 50), ("adaptive", 100), ("adaptive", 150)}  # 150: seed 1 stopped
    assert float(rows["fixed", 100]["mean_return"]) == 8.0 and float(rows["fixed", 100]["mean_return_sd"]) == 2.0
    # normalised, with R_e = 10 and R_random = 2: (6 - 2) / 8 = 0.5 and (10 - 2) / 8 = 1, so 0.75
    assert int(rows["fixed", 100]["n"]) == 2 and float(rows["fixed", 100]["normalized_return"]) == 0.75
    text = (out / "periodic_tests.md").read_text()
    assert "| env steps | fixed (n=2) | adaptive (n=1) |" in text
    assert "| 100 | 8 ± 2 (75.0 %) | 9 ± 0 (87.5 %) |" in text and "| 150 | - | 11 ± 0 (112.5 %) |" in text
    assert "Walker2d-v5" not in text  # no periodic tests, no table
    assert write_periodic_tests(collect_runs(str(runs / "no_periodic"), experts)[0], str(tmp_path / "none")) == []


def test_a_test_made_past_its_checkpoint_shares_the_checkpoints_row(tmp_path):
    # PPO tests at the end of the first rollout past each multiple of eval_every: 51 and 102 for eval_every 50
    runs = tmp_path / "runs"
    for config, tests in (("fixed", [(50, 2.0), (100, 6.0)]), ("ppo_gail", [(51, 3.0), (102, 7.0), (153, 9.0)])):
        folder = runs / config
        write_fake_run(folder, "Hopper-v5", config, 1, 1e-3, [5.0, 15.0], [0.0] * 30)
        config_json = json.loads((folder / "config.json").read_text())
        (folder / "config.json").write_text(json.dumps({**config_json, "eval_every": 50}))
        with open(folder / "evals.csv", "w", newline="") as file:
            csv.writer(file).writerows([["global_step", "mean_return"], *tests])
    out = tmp_path / "out"
    out.mkdir()
    write_periodic_tests(collect_runs(str(runs), str(fake_experts(tmp_path)))[0], str(out))
    text = (out / "periodic_tests.md").read_text()
    assert "| 50 | 3 ± 0 (12.5 %, at 51) | 2 ± 0 (0.0 %) |" in text  # ppo_gail's column first, in the paper's order
    assert "| 100 | 7 ± 0 (62.5 %, at 102) | 6 ± 0 (50.0 %) |" in text
    assert "| 150 | 9 ± 0 (87.5 %, at 153) | - |" in text
    with open(out / "periodic_tests.csv") as file:
        rows = {(row["config"], int(row["checkpoint"])): int(row["global_step"]) for row in csv.DictReader(file)}
    assert rows == {("fixed", 50): 50, ("fixed", 100): 100, ("ppo_gail", 50): 51, ("ppo_gail", 100): 102, ("ppo_gail", 150): 153}


def _lunar_actor_checkpoint(run_dir, step, weight):
    """A checkpoint.pt as the GAIL scripts save it, holding a small untrained LunarLander actor, at `step`."""
    torch.manual_seed(step)
    trunk, mean = torch.nn.Sequential(torch.nn.Linear(8, 16), torch.nn.ReLU(), torch.nn.Linear(16, 16)), torch.nn.Linear(16, 2)
    actor = {**{f"trunk.{k}": v for k, v in trunk.state_dict().items()}, **{f"mean.{k}": v for k, v in mean.state_dict().items()},
             "action_scale": torch.ones(2), "action_bias": torch.zeros(2)}  # fmt: skip
    torch.save({"actor": actor, "args": {"env_id": "LunarLanderContinuous-v3", "seed": 1}, "global_step": step,
                "exploration_weight": weight, "replay_buffer": {}}, run_dir / "checkpoint.pt")  # fmt: skip


def _episodes_to(run_dir, step):
    with open(run_dir / "episodes.csv", "w", newline="") as file:
        csv.writer(file).writerows([["episode", "global_step", "return", "length", "exploration_weight"], [1, step, -100.0, step, 0.1]])


def test_snapshot_tests_copy_the_actor_at_each_multiple_and_test_it_into_evals_csv(tmp_path):
    run_dir = tmp_path / "sweep" / "LunarLanderContinuous-v3" / "old" / "seed_1" / "runs" / "r"
    run_dir.mkdir(parents=True)
    (run_dir / "config.json").write_text(json.dumps({"env_id": "LunarLanderContinuous-v3", "exp_name": "old", "seed": 1}))
    take = lambda: snapshot_tests.take_snapshot(str(run_dir), 1000)  # noqa: E731
    _episodes_to(run_dir, 900)
    assert take() is None  # no multiple passed yet
    _episodes_to(run_dir, 1300)
    assert take() is None  # passed, but no checkpoint written yet
    _lunar_actor_checkpoint(run_dir, 950, 0.3)
    assert take() is None  # the newest checkpoint is from before the multiple: wait for the next one
    _lunar_actor_checkpoint(run_dir, 1200, 0.3)
    assert take().endswith("step_1000.pt")
    _lunar_actor_checkpoint(run_dir, 1900, 0.2)
    assert take() is None  # the multiple has its copy
    _episodes_to(run_dir, 3400)
    _lunar_actor_checkpoint(run_dir, 3300, 0.1)
    assert take().endswith("step_3000.pt")  # 2000 was passed unseen: it stays missing
    args = snapshot_tests.Args(source=[str(tmp_path / "sweep")], test=True, episodes=2, experts_dir=os.path.join(ROOT, "experts"))
    rows = snapshot_tests.test_snapshots(str(run_dir), args)
    with open(run_dir / "evals.csv") as file:
        written = list(csv.DictReader(file))
    assert [(r["checkpoint"], r["global_step"], r["exploration_weight"]) for r in written] == [("1000", "1200", "0.3"), ("3000", "3300", "0.1")]
    snapshot = torch.load(run_dir / "snapshots" / "step_1000.pt", weights_only=False)
    policy = evaluate.deterministic_policy(snapshot["actor"])
    expected = evaluate.run_test_episodes(policy, "LunarLanderContinuous-v3", 1, 2)  # the test protocol's seeds for seed 1
    assert rows[0]["mean_return"] == pytest.approx(float(np.mean(expected)))
    assert float(written[0]["mean_return"]) == pytest.approx(float(np.mean(expected)))
    (run_dir / "eval.json").write_text(json.dumps({"returns": [1.0], "expert_mean_return": 200.0}))
    out = tmp_path / "out"
    out.mkdir()
    write_periodic_tests(collect_runs(str(tmp_path / "sweep"))[0], str(out))
    text = (out / "periodic_tests.md").read_text()
    assert "| 1k |" in text and ", at 1200)" in text and "| 3k |" in text and ", at 3300)" in text and "| 2k |" not in text


def test_snapshot_tests_keep_an_eval_every_evals_csv_and_refuse_bad_input(tmp_path):
    run_dir = tmp_path / "sweep" / "r"
    run_dir.mkdir(parents=True)
    (run_dir / "config.json").write_text(json.dumps({"env_id": "LunarLanderContinuous-v3", "exp_name": "fixed", "seed": 1}))
    _episodes_to(run_dir, 1500)
    _lunar_actor_checkpoint(run_dir, 1200, 0.1)
    (run_dir / "evals.csv").write_text("global_step,mean_return\n1000,5.0\n")
    result = run_script(tmp_path, "benchmarks/snapshot_tests.py", "--source", tmp_path / "sweep", "--every", 1000, "--test", check=False)
    assert result.returncode == 0 and not (run_dir / "snapshots").exists()  # nothing copied, nothing tested
    assert snapshot_tests.take_snapshot(str(run_dir), 1000).endswith("step_1000.pt")
    result = run_script(tmp_path, "benchmarks/snapshot_tests.py", "--source", tmp_path / "sweep", "--every", 1000, "--test", check=False)
    assert_input_error(result, "evals.csv", "--eval-every", "not replaced")
    assert (run_dir / "evals.csv").read_text() == "global_step,mean_return\n1000,5.0\n"
    _episodes_to(run_dir, 2500)
    torch.save({"global_step": 2100, "policy": {}}, run_dir / "checkpoint.pt")  # another script's checkpoint
    with pytest.raises(snapshot_tests.InputError, match="checkpoint.pt: not a GAIL script's checkpoint .no actor, args"):
        snapshot_tests.take_snapshot(str(run_dir), 1000)
    assert_input_error(run_script(tmp_path, "benchmarks/snapshot_tests.py", "--source", tmp_path / "sweep", check=False), "--follow or --test")
    assert_input_error(run_script(tmp_path, "benchmarks/snapshot_tests.py", "--source", tmp_path / "nowhere", "--test", check=False),
                       "--source", "not a folder")  # fmt: skip


def test_report_skips_broken_runs_and_refuses_an_unusable_out(tmp_path):
    runs = tmp_path / "runs"
    write_fake_run(runs / "good", "Hopper-v5", "fixed", 1, 1e-3, [5.0, 15.0], [0.0] * 30)
    write_fake_run(runs / "nan_test", "Hopper-v5", "fixed", 2, 1e-3, [5.0, float("nan")], [0.0] * 30)
    write_fake_run(runs / "nan_train", "Hopper-v5", "fixed", 3, 1e-3, [5.0, 15.0], [0.0] * 29 + [float("nan")])
    write_fake_run(runs / "list_env", "Hopper-v5", "fixed", 4, 1e-3, [5.0, 15.0], [0.0] * 30)
    (runs / "list_env" / "config.json").write_text(json.dumps({"env_id": ["Hopper-v5"], "exp_name": "fixed", "seed": 4}))
    write_fake_run(runs / "str_alpha", "Hopper-v5", "other", 5, "0.01", [5.0, 15.0], [0.0] * 30)
    result = run_script(tmp_path, "evaluate.py", "report", "--runs", runs, "--out", tmp_path / "out")
    assert "3 run(s) skipped" in result.stdout and "NaN or inf" in result.stdout and "must be strings" in result.stdout
    with open(tmp_path / "out" / "summary.csv") as file:
        rows = {row["config"]: row for row in csv.DictReader(file)}
    assert set(rows) == {"fixed", "other"} and int(rows["fixed"]["n"]) == 1  # a string alpha is dropped, not compared
    (tmp_path / "afile").write_text("")
    for out in ("afile", "afile/sub"):
        result = run_script(tmp_path, "evaluate.py", "report", "--runs", runs, "--out", out, check=False)
        assert_input_error(result, f"--out {out}", "cannot make the folder")


def test_metrics_refuse_non_finite_returns():
    for function in (reward_sd, lambda r: expert_surpassing_rate(r, 1.0), convergence_episode):
        with pytest.raises(ValueError, match="finite"):
            function([1.0] * 25 + [float("nan")])
    with pytest.raises(ValueError, match="finite"):
        expert_surpassing_rate([1.0, 2.0], float("nan"))


def test_absorbing_check_reads_a_gail_checkpoint_and_refuses_others(tiny_experts, tmp_path):
    folder = tiny_experts("Hopper-v5")
    run_script(folder, "td3_sac_gail_fixed.py", "--env-id", "Hopper-v5", "--total-timesteps", 300, "--learning-starts", 100, "--batch-size", 32,
               "--eval-every", 0, "--eval-episodes", 0, "--torch-threads", 1, "--exp-name", "abs_check")  # fmt: skip
    result = run_script(folder, "benchmarks/absorbing_check.py", "--checkpoint", only_run(folder, "abs_check") / "checkpoint.pt")
    lines = result.stdout.splitlines()
    assert lines[0].startswith("step 300;") and [line.split(":")[0].strip() for line in lines[1:]] == ["expert", "policy", "s_abs", "gap"]
    gamma = float(lines[-1].split("Gamma ")[1].split()[0])
    per_dimension = [float(x) for x in lines[-1].split("alone:")[1].split(",")]
    assert len(per_dimension) == 3 and min(per_dimension) >= 0  # Hopper has 3 action dimensions
    # Gamma is the variance-weighted mean of the per-dimension gaps, so it lies between them (to the print's 0.01)
    assert min(per_dimension) - 0.01 <= gamma <= max(per_dimension) + 0.01
    (tmp_path / "bad.pt").write_bytes(b"garbage")
    assert_input_error(run_script(tmp_path, "benchmarks/absorbing_check.py", "--checkpoint", tmp_path / "bad.pt", check=False), "--checkpoint")


def test_every_committed_report_regenerates_from_its_committed_runs(tmp_path):
    # the committed results parse, and each results/<name>/report is what `evaluate.py report` makes of them
    result = run_script(tmp_path, "benchmarks/reports.py", "--check", check=False)
    assert result.returncode == 0 and "all up to date" in result.stdout, result.stdout + result.stderr


def test_the_ablations_fixed_and_adaptive_runs_are_table_iis_runs_copied():
    """Table III's fixed and adaptive rows (and Fig. 3's default alpha) are the same commands as Table II's
    Hopper runs, so those runs are copied in, not rerun: each copy must stay byte for byte Table II's."""
    table2, copies = os.path.join(ROOT, "results", "table2"), []
    for name in ("ablation", "alpha"):
        for path in glob.glob(os.path.join(ROOT, "results", name, "**", "config.json"), recursive=True):
            run = os.path.dirname(path)
            with open(path) as file:
                if json.load(file)["exp_name"] not in ("fixed", "adaptive"):
                    continue
            twin = os.path.join(table2, os.path.relpath(run, os.path.join(ROOT, "results", name)))
            assert sorted(os.listdir(run)) == sorted(os.listdir(twin)), run
            _, differ, errors = filecmp.cmpfiles(run, twin, os.listdir(run), shallow=False)
            assert not differ and not errors, (run, differ, errors)
            copies.append(run)
    assert len(copies) >= 6, copies  # Hopper fixed and adaptive, seeds 1-3, in results/ablation


def markdown_tables(text):
    """Each run of consecutive lines that start with "|": a table, its header first."""
    tables, current = [], []
    for line in [*text.splitlines(), ""]:
        if line.startswith("|"):
            current.append(line.rstrip())
        elif current:
            tables.append(current)
            current = []
    return tables


def test_report_rows_follow_the_paper_then_the_numbers_in_configuration_names():
    names = ["fixed", "alpha_1e-2", "alpha_5e-4", "ppo_gail_disc32", "alpha_1e-4", "sac_gail", "alpha_5e-3", "ppo_gail_disc5",
             "adaptive", "adaptive_old_defaults", "td3_gail", "ppo_gail"]  # fmt: skip
    assert sorted(names, key=config_order) == ["ppo_gail", "td3_gail", "sac_gail", "fixed", "adaptive", "adaptive_old_defaults",
                                               "alpha_1e-4", "alpha_5e-4", "alpha_5e-3", "alpha_1e-2", "ppo_gail_disc5",
                                               "ppo_gail_disc32"]  # fmt: skip


def test_the_readme_shows_report_tables_only_as_the_committed_reports_have_them():
    """A table in the README or docs/ with a report's header (summary, Table II, time to expert, periodic tests)
    is rows of one committed report table (results/*/report/*.md, results/summary/*.md) with that header, in its
    order: none is typed in, none is stale. The README shows at least one (its Table II)."""
    reports = {}
    for path in glob.glob(os.path.join(ROOT, "results", "*", "report", "*.md")) + glob.glob(os.path.join(ROOT, "results", "summary", "*.md")):
        with open(path) as file:
            for table in markdown_tables(file.read()):
                reports.setdefault(table[0], []).append(table[2:])
    checked = []
    for path in [os.path.join(ROOT, "README.md"), *sorted(glob.glob(os.path.join(ROOT, "docs", "*.md")))]:
        with open(path) as file:
            found = [table for table in markdown_tables(file.read()) if table[0].startswith(("| env |", "| env steps |"))]
        if path.endswith("README.md"):
            assert found, "the README shows no report table"
        checked += found
    for table in checked:
        assert table[0] in reports, table[0]
        stale = [row for row in table[2:] if not any(row in rows for rows in reports[table[0]])]
        assert not stale, stale
        assert any([row for row in rows if row in table[2:]] == table[2:] for rows in reports[table[0]]), table


def test_the_docs_show_the_shipped_experts_table_as_expert_table_prints_it(tmp_path):
    (printed,) = markdown_tables(run_script(tmp_path, "benchmarks/expert_table.py").stdout)
    with open(os.path.join(ROOT, "docs", "experts.md")) as file:
        assert printed in markdown_tables(file.read())


def test_the_report_check_names_a_stale_or_missing_file(tmp_path):
    shutil.copytree(os.path.join(ROOT, "results", "table2"), tmp_path / "results" / "table2")
    report_dir = tmp_path / "results" / "table2" / "report"
    (report_dir / "summary.md").write_text("stale\n")
    (report_dir / "time_to_expert.csv").unlink()
    (report_dir / "a_renamed_figure.png").write_bytes(b"old")
    result = run_script(tmp_path, "benchmarks/reports.py", "--results", tmp_path / "results", "--check", check=False)
    assert result.returncode == 1
    assert "summary.md: differs" in result.stdout and "time_to_expert.csv: not committed" in result.stdout
    assert "a_renamed_figure.png: no longer made by the report" in result.stdout
    assert f"{tmp_path / 'results' / 'summary'}/headline.png: not committed" in result.stdout  # drawn from table2's runs
    run_script(tmp_path, "benchmarks/reports.py", "--results", tmp_path / "results")  # rewriting makes it pass again
    assert not (report_dir / "a_renamed_figure.png").exists()
    assert (tmp_path / "results" / "summary" / "table2_compact.md").exists()
    assert run_script(tmp_path, "benchmarks/reports.py", "--results", tmp_path / "results", "--check").returncode == 0


def test_w_and_the_gap_are_drawn_only_for_configurations_with_a_controller(tmp_path):
    runs, experts = tmp_path / "runs", fake_experts(tmp_path)
    # every fake run logs w = 0.1 + 0.001 i at its episode i, but only an adaptive run has a controller
    write_fake_run(runs / "fixed", "Hopper-v5", "fixed", 1, 1e-3, [5.0, 15.0], [0.0] * 30)
    for seed in (1, 2):
        write_fake_run(runs / f"adaptive_{seed}", "Hopper-v5", "adaptive", seed, 1e-3, [5.0, 15.0], [0.0] * 30,
                       adaptive=True)  # fmt: skip
    (panel,) = figures_drawn(runs, experts, tmp_path / "out")["exploration_weight_per_seed.png"]
    labelled = [line for line in panel["lines"] if not line["label"].startswith("_")]
    assert [line["label"] for line in labelled] == ["adaptive (n=2)"]
    assert labelled[0]["color"] == CONFIG_COLORS["adaptive"]
    assert len(panel["lines"]) == 3  # a thin line per seed under the mean, and nothing for fixed
    for line in panel["lines"]:  # nothing drawn past the data
        assert 0.1 <= min(line["y"]) and max(line["y"]) <= 0.1 + 0.001 * 29 + 1e-12
    shutil.rmtree(runs / "adaptive_1")
    shutil.rmtree(runs / "adaptive_2")
    written, _ = report(ReportArgs(runs=str(runs), out=str(tmp_path / "out2"), experts_dir=str(experts)))
    assert "exploration_weight_per_seed.png" not in written and "imitation_gap_per_seed.png" not in written


def test_training_curves_average_the_seeds_only_on_the_steps_all_of_them_reached(tmp_path):
    runs, experts = tmp_path / "runs", fake_experts(tmp_path)
    write_fake_run(runs / "short", "Hopper-v5", "fixed", 1, 1e-3, [5.0], [0.0] * 10)  # episodes end at steps 100..1000
    write_fake_run(runs / "long", "Hopper-v5", "fixed", 2, 1e-3, [5.0], [10.0] * 20)  # 100..2000
    (panel,) = figures_drawn(runs, experts, tmp_path / "out")["training_return_by_config.png"]
    (mean,) = [line for line in panel["lines"] if line["label"] == "fixed (n=2)"]
    assert mean["x"][0] == 100 and mean["x"][-1] == 1000  # the shorter seed's end, not the longer's
    assert np.allclose(mean["y"], 5.0)  # (0 + 10) / 2 at every step both reached
    seeds = [line for line in panel["lines"] if line["label"].startswith("_")]
    assert sorted(line["x"][-1] for line in seeds) == [1000, 2000]  # each seed drawn whole, on its own
    assert {line["color"] for line in seeds} == {CONFIG_COLORS["fixed"]}
    assert not (tmp_path / "out" / "reward_curves.png").exists()  # no figure against the episode index


def test_a_configuration_keeps_its_colour_in_every_report(tmp_path):
    experts = fake_experts(tmp_path)
    first, second = tmp_path / "first", tmp_path / "second"
    for folder, configs in ((first, ("fixed", "adaptive")),
                            (second, ("alpha_1e-2", "adaptive", "brand_new", "another_new"))):  # fmt: skip
        for config in configs:
            write_fake_run(folder / config, "Hopper-v5", config, 1, 1e-3, [5.0, 15.0], [0.0] * 30)
    colours = []
    for folder in (first, second):
        (panel,) = figures_drawn(folder, experts, tmp_path / f"out_{folder.name}")["training_return_by_config.png"]
        by_config = [line for line in panel["lines"] if " (n=" in line["label"]]
        colours.append({line["label"].split(" (n=")[0]: line["color"] for line in by_config})
    assert colours[0]["adaptive"] == colours[1]["adaptive"] == CONFIG_COLORS["adaptive"]
    assert len(set(colours[1].values())) == 4  # names outside the mapping get colours of their own too
    assert config_colors(["brand_new"])["brand_new"] == config_colors(["fixed", "brand_new", "adaptive"])["brand_new"]
    for folder in glob.glob(os.path.join(ROOT, "results", "*", "")):  # each committed report: distinct, mapped
        paths = glob.glob(os.path.join(folder, "**", "config.json"), recursive=True)
        names = {json.load(open(path))["exp_name"] for path in paths}
        if names:
            assert names <= set(CONFIG_COLORS) and len(set(config_colors(sorted(names)).values())) == len(names), folder


def test_the_report_needs_each_envs_random_return(tmp_path):
    runs = tmp_path / "runs"
    write_fake_run(runs / "fixed", "Hopper-v5", "fixed", 1, 1e-3, [5.0, 15.0], [0.0] * 30)
    experts = tmp_path / "experts"
    experts.mkdir()
    flags = ["report", "--runs", runs, "--out", tmp_path / "out", "--experts-dir"]
    (experts / "Hopper-v5.json").write_text(json.dumps({"env_id": "Hopper-v5", "expert_mean_return": 10.0}))
    result = run_script(tmp_path, "evaluate.py", *flags, experts, check=False)
    assert_input_error(result, "Hopper-v5.json records no random_return", "R_random")
    (experts / "Hopper-v5.json").write_text(json.dumps({"env_id": "Hopper-v5", "random_return": "low"}))
    result = run_script(tmp_path, "evaluate.py", *flags, experts, check=False)
    assert_input_error(result, "random_return 'low' is not a finite number")
    result = run_script(tmp_path, "evaluate.py", *flags, tmp_path, check=False)
    assert_input_error(result, "Hopper-v5.json: not found", "--experts-dir")


def test_every_shipped_expert_records_its_random_return():
    import generate_experts

    for path in sorted(glob.glob(os.path.join(ROOT, "experts", "*.json"))):
        meta = json.loads(open(path).read())
        assert np.isfinite(meta["random_return"]), path
        assert generate_experts.clearly_above_random(meta["expert_mean_return"], meta["random_return"]), path
        if meta["env_id"] in ("Hopper-v5", "Walker2d-v5"):  # quick to re-measure: 100 short random episodes each
            assert evaluate.random_policy_return(meta["env_id"], meta["args"]["seed"]) == meta["random_return"]


def summary_runs(tmp_path):
    """fixed and adaptive on two envs with seeds 1-3, and a configuration run on Hopper only. With R_e = 10 and
    R_random = 2, a test return R scores (R - 2) / 8: fixed scores 1, 0.5, 0.75 on Hopper and 0, 1, 0.25 on Walker."""
    runs = tmp_path / "runs"
    returns = {("Hopper-v5", "fixed"): [10.0, 6.0, 8.0], ("Walker2d-v5", "fixed"): [2.0, 10.0, 4.0],
               ("Hopper-v5", "adaptive"): [10.0, 10.0, 10.0], ("Walker2d-v5", "adaptive"): [6.0, 10.0, 14.0],
               ("Hopper-v5", "adaptive_old_defaults"): [4.0, 4.0, 4.0]}  # fmt: skip
    for (env_id, config), values in returns.items():
        for seed, value in enumerate(values, 1):
            write_fake_run(runs / env_id / config / str(seed), env_id, config, seed, 1e-3, [value], [0.0] * 30,
                           adaptive=config != "fixed")  # fmt: skip
    return collect_runs(str(runs), str(fake_experts(tmp_path)))[0]


def test_the_summary_aggregates_table_ii_with_rliable_the_same_on_every_build(tmp_path):
    runs = summary_runs(tmp_path)
    state = np.random.get_state()[1].copy()
    written = write_summary(runs, str(tmp_path / "a"))
    assert np.array_equal(np.random.get_state()[1], state)  # the bootstrap's seed leaves the global generator be
    assert {"headline.png", "aggregate.png", "table2_compact.md"} <= set(written)
    with open(tmp_path / "a" / "aggregate.csv") as file:
        rows = {row.pop("config"): {key: float(value) for key, value in row.items()} for row in csv.DictReader(file)}
    # fixed's six scores: the IQM drops the lowest and the highest, (0.25 + 0.5 + 0.75 + 1) / 4; the optimality
    # gap is the mean shortfall below 1, (0 + 0.5 + 0.25 + 1 + 0 + 0.75) / 6
    assert rows["fixed"]["iqm"] == pytest.approx(0.625) and rows["fixed"]["optimality_gap"] == pytest.approx(2.5 / 6)
    assert rows["fixed"]["runs"] == 6 and set(rows) == {"fixed", "adaptive"}
    for row in rows.values():
        assert row["iqm_low"] <= row["iqm"] <= row["iqm_high"]
        assert row["optimality_gap_low"] <= row["optimality_gap"] <= row["optimality_gap_high"]
    assert rows["adaptive"]["iqm_low"] < rows["adaptive"]["iqm_high"]  # an interval, not a point
    table = (tmp_path / "a" / "table2_compact.md").read_text()
    assert "| env | fixed (n=3) | adaptive (n=3) |" in table
    assert "| Hopper-v5 | 75.0 ± 20.4 | 100.0 ± 0.0 |" in table
    assert "| Walker2d-v5 | 41.7 ± 42.5 | 100.0 ± 40.8 |" in table
    low, high = 100 * rows["fixed"]["iqm_low"], 100 * rows["fixed"]["iqm_high"]
    assert f"| IQM (95 % CI) | 62.5 ({low:.1f} to {high:.1f})" in table
    assert "left out: adaptive_old_defaults" in table and "(R − R_random) / (R̄_e − R_random)" in table
    write_summary(runs, str(tmp_path / "b"))
    for name in written:  # reproducible byte for byte, the figures and the bootstrap's intervals included
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name


def test_the_report_and_the_evaluator_do_not_import_each_other():
    import ast

    for name in ("common/report.py", "common/metrics.py"):
        tree = ast.parse(open(os.path.join(ROOT, name)).read())
        imported = {alias.name for node in ast.walk(tree) if isinstance(node, ast.Import) for alias in node.names}
        imported |= {node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)}
        assert "evaluate" not in imported, name
    assert evaluate.test_report is common.report.test_report  # one metric, reached from both
