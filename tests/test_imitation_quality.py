"""The imitation-quality pieces of docs/algorithm.md on constructed inputs: the gap controller, R^E on R^I's scale,
absorbing states at a termination and at a truncation, and the seed streams."""

import json
import math
import os

import numpy as np
import pytest
import torch

from conftest import ROOT, csv_rows, only_run, run_script
from common.envs import derived_seeds
from common.metrics import normalized_return
from td3_sac_gail_adaptive import imitation_gap, learning_signal, next_exploration_weight
from td3_sac_gail_fixed import Discriminator, exploration_reward

DEFAULTS = dict(target_progress=0.1, adaptation_rate=0.05, max_change=0.01, min_weight=0.0, max_weight=0.5, gap_threshold=0.75)


def step(weight, progress, gap, target_progress, gap_threshold, **bounds):
    """One controller update: g_t from the progress and the gap, then w_{t+1}."""
    return next_exploration_weight(weight, learning_signal(progress, target_progress, gap, gap_threshold), **bounds)


# the gap controller (§6)


def test_a_stall_far_from_the_expert_raises_w():
    assert step(0.1, 0.0, 0.9, **DEFAULTS) == pytest.approx(0.11)


def test_a_flat_signal_near_the_expert_lowers_w():
    assert step(0.1, 0.0, 0.05, **DEFAULTS) == pytest.approx(0.09)
    assert step(0.1, -1.0, 0.0, **DEFAULTS) == pytest.approx(0.09)  # even a regression


def test_the_paper_rule_still_raises_w_on_the_same_flat_signal():
    assert step(0.1, 0.0, None, **DEFAULTS) == pytest.approx(0.11)


def test_the_gap_switches_between_the_two_rules():
    paper_stall = math.tanh(1.0)
    assert learning_signal(0.0, 0.1, gap=0.75, gap_threshold=0.75) == pytest.approx(paper_stall)  # far: the paper's rule
    assert learning_signal(0.0, 0.1, gap=0.7, gap_threshold=0.75) == -1.0  # near: more imitation
    assert learning_signal(-2.0, 0.1, gap=0.1, gap_threshold=0.75) == -1.0  # near, even when it regresses
    assert learning_signal(1.0, 0.1, gap=2.0) == pytest.approx(learning_signal(1.0, 0.1))  # fast progress: w falls either way
    assert learning_signal(0.0, 0.1, gap=None) == pytest.approx(paper_stall)


@pytest.mark.parametrize("gap", [0.0, 0.2, 0.75, 1.0, 3.0])
@pytest.mark.parametrize("progress", [-3.0, -0.1, 0.0, 0.1, 3.0])
@pytest.mark.parametrize("weight", [0.0, 0.005, 0.25, 0.5])
def test_the_bounds_hold_with_a_gap(weight, progress, gap):
    new = step(weight, progress, gap, **DEFAULTS)
    assert abs(new - weight) <= 0.01 + 1e-12 and 0.0 <= new <= 0.5


@pytest.mark.parametrize("gap", [math.nan, math.inf])
def test_a_gap_it_cannot_use_is_rejected(gap):
    with pytest.raises(ValueError, match="gap"):
        step(0.1, 0.0, gap, **DEFAULTS)


def test_imitation_gap_by_hand():
    expert = np.array([[1.0, 2.0], [-1.0, -2.0]])  # action variances 1 and 4
    assert imitation_gap(expert, expert, [1.0, 1.0]) == 0.0  # a copy of the expert
    assert imitation_gap(np.zeros((2, 2)), expert, [1.0, 1.0]) == pytest.approx(1.0)  # the expert's mean action
    assert imitation_gap([[1.0, 0.0], [-1.0, 0.0]], expert, [1.0, 1.0]) == pytest.approx(0.8)  # 4 of the 5 missed
    # a dimension the expert keeps constant: its variance is floored at (0.05 scale)^2 = 0.0025
    assert imitation_gap([[0.55], [0.45]], [[0.5], [0.5]], [1.0]) == pytest.approx(1.0)


def test_imitation_gap_does_not_depend_on_the_action_units():
    rng = np.random.default_rng(0)
    expert, policy = rng.normal(0, 1, (500, 3)), rng.normal(0, 1, (500, 3))
    scale = np.array([1.0, 2.0, 0.5])
    assert imitation_gap(policy * 10, expert * 10, scale * 10) == pytest.approx(imitation_gap(policy, expert, scale))
    assert imitation_gap(policy, expert, scale) == pytest.approx(2.0, rel=0.15)  # independent draws: twice the variance


def test_imitation_gap_takes_one_scale_for_every_dimension():
    expert = np.array([[1.0, 2.0], [-1.0, -2.0]])
    assert imitation_gap(np.zeros((2, 2)), expert, 1.0) == imitation_gap(np.zeros((2, 2)), expert, [1.0, 1.0])


# R^E (§3, step 4)


def test_exploration_reward_on_the_imitation_scale():
    log_prob = torch.tensor([-1.0, -2.0, -3.0, -6.0])
    imitation = torch.tensor([0.1, 0.3, 0.2, 0.6])
    unit = exploration_reward(log_prob)
    assert float(unit.mean()) == pytest.approx(0.0, abs=1e-6) and float(unit.std()) == pytest.approx(1.0, rel=1e-5)
    scaled = exploration_reward(log_prob, imitation)
    assert torch.allclose(scaled, unit * imitation.std())
    assert float(scaled.std()) == pytest.approx(float(imitation.std()), rel=1e-5)
    assert float(scaled[3]) > 0  # h = -log pi is largest where log pi is lowest


def test_exploration_reward_ignores_the_absorbing_states_in_its_statistics():
    log_prob = torch.tensor([-1.0, -2.0, -3.0, -6.0])
    imitation = torch.tensor([0.1, 0.3, 0.2, 0.6])
    with_absorbing = exploration_reward(torch.cat([log_prob, torch.tensor([-50.0, 40.0])]), torch.cat([imitation, torch.tensor([9.0, -9.0])]),
                                        torch.tensor([1.0, 1, 1, 1, 0, 0]))  # fmt: skip
    assert torch.allclose(with_absorbing[:4], exploration_reward(log_prob, imitation), atol=1e-6)  # as if s_abs were not there
    assert with_absorbing[4:].tolist() == [0.0, 0.0]


# absorbing states (§4)


def test_the_absorbing_state_is_zero_in_the_discriminators_inputs():
    expert_obs = torch.tensor([[1.0, 10.0, 0.0], [3.0, 30.0, 0.0], [5.0, 20.0, 0.0]])  # the last column is the indicator
    disc = Discriminator(expert_obs, torch.tensor([[0.5], [-0.5], [0.0]]), hidden_dim=4)
    absorbing_obs, absorbing_action = disc.absorbing_state()
    assert absorbing_obs.tolist() == [3.0, 20.0, 1.0] and absorbing_action.tolist() == [0.0]
    assert disc.normalize(absorbing_obs, absorbing_action).tolist() == [0.0, 0.0, Discriminator.INDICATOR_SCALE, 0.0]  # far from every real state
    assert disc.normalize(expert_obs, torch.zeros(3, 1))[:, 2].tolist() == [0.0, 0.0, 0.0]  # the indicator is not rescaled


def toy_replay_buffer(tmp_path, *flags):
    """The replay buffer of a run on the toy env, all random actions (no update), read from its checkpoint."""
    experts = tmp_path / "toy.npz"
    obs = np.array([[0.0, 1.0], [1.0, 1.0], [2.0, 1.0]], dtype=np.float32)  # one terminating episode of 3 steps
    np.savez(experts, observations=obs, actions=np.zeros((3, 1), np.float32), next_observations=obs + [1.0, 0.0],
             terminations=np.array([0, 0, 1]), episode_returns=np.array([1.0]), episode_lengths=np.array([3]), episode_starts=np.array([0]))  # fmt: skip
    os.environ["PYTHONPATH"] = ROOT
    run_script(tmp_path, "td3_sac_gail_fixed.py", "--env-id", "tests.toy_env:ToyEnding-v0", "--expert-path", experts,
               "--total-timesteps", 14, "--learning-starts", 100, "--eval-episodes", 0, "--eval-every", 0, *flags)  # fmt: skip
    (run,) = (tmp_path / "runs").iterdir()
    buffer = torch.load(run / "checkpoint.pt", weights_only=False)["replay_buffer"]
    return [tuple(buffer[key][i].tolist() for key in ("obs", "actions", "next_obs", "terminations")) for i in range(buffer["size"])]


def test_a_termination_leads_into_the_absorbing_state_and_a_truncation_does_not(tmp_path):
    rows = toy_replay_buffer(tmp_path, "--absorbing-states", "True")  # the toy expert terminates: off by default
    # episode 1 terminates at its 3rd step: 3 real transitions, then s_abs's self-loop
    real = [row for row in rows if row[0][2] == 0.0]
    absorbing = [row for row in rows if row[0][2] == 1.0]
    (s_abs, a_abs, next_of_abs, done_of_abs) = absorbing[0]
    assert next_of_abs == s_abs and done_of_abs == 0.0 and s_abs[2] == 1.0 and a_abs == [0.0]
    assert rows[2][2] == s_abs and rows[2][3] == 0.0  # s -> s_abs, which bootstraps (not terminated)
    assert rows[3] == absorbing[0]
    # episode 2 runs into the 4-step limit: its last transition keeps the true s' and bootstraps
    episode_two = [row for row in real if row[0][1] == 2.0]
    assert len(episode_two) == 4
    assert episode_two[-1][2] == [4.0, 2.0, 0.0] and episode_two[-1][3] == 0.0
    # 14 env steps: episodes of 3, 4, 3, 4 steps; each termination adds one absorbing transition
    assert len(real) == 14 and len(absorbing) == 2
    assert all(row[3] == 0.0 for row in rows)


def test_without_absorbing_states_a_termination_cuts_the_bootstrap(tmp_path):
    rows = toy_replay_buffer(tmp_path, "--absorbing-states", "False")
    assert len(rows) == 14 and all(row[0][2] == 0.0 and row[2][2] == 0.0 for row in rows)
    assert rows[2][3] == 1.0 and rows[2][2] == [3.0, 1.0, 0.0]  # the true s', terminated
    assert [row[3] for row in rows].count(1.0) == 2


# seed streams (§8)


def test_neighbouring_seeds_share_no_test_start_and_no_reseed():
    for stream in ("test", "reseed"):
        first, second, third = (set(derived_seeds(seed, stream, 100)) for seed in (1, 2, 3))
        assert not (first & second) and not (second & third) and not (first & third)
    assert not set(derived_seeds(1, "test", 100)) & set(derived_seeds(1, "reseed", 100))


def test_a_short_test_is_the_first_episodes_of_the_long_one():
    assert derived_seeds(1, "test", 20) == derived_seeds(1, "test", 100)[:20]


# the periodic test, the shared randomness of fixed and adaptive, and the expert yardstick, on real runs

LL = "LunarLanderContinuous-v3"
RUN = ("--env-id", LL, "--total-timesteps", 600, "--learning-starts", 200, "--batch-size", 32, "--eval-episodes", 2, "--torch-threads", 1)


def test_periodic_tests_are_logged_and_leave_training_untouched(tiny_experts):
    folder = tiny_experts(LL)
    run_script(folder, "td3_sac_gail_fixed.py", *RUN, "--eval-every", 0, "--exp-name", "no_tests")
    run_script(folder, "td3_sac_gail_fixed.py", *RUN, "--eval-every", 200, "--eval-every-episodes", 2, "--exp-name", "tests")
    untested, tested = only_run(folder, "no_tests"), only_run(folder, "tests")
    assert csv_rows(untested / "episodes.csv") == csv_rows(tested / "episodes.csv")
    assert csv_rows(untested / "evals.csv") == [["global_step", "mean_return", "reward_sd", "expert_surpassing_rate",
                                                 "normalized_return", "exploration_weight"]]  # fmt: skip
    header, *evals = csv_rows(tested / "evals.csv")
    assert [int(row[0]) for row in evals] == [200, 400, 600]
    report = json.loads((tested / "eval.json").read_text())
    for row in evals:
        values = dict(zip(header, map(float, row)))
        assert 0 <= values["expert_surpassing_rate"] <= 100 and values["reward_sd"] >= 0
        floor = report["random_return"] or 0.0  # R_random where the script recorded it, else test_report's 0
        expected = normalized_return(values["mean_return"], report["expert_mean_return"], floor)
        assert values["normalized_return"] == pytest.approx(expected, nan_ok=True)
    # the last periodic test and the final test see the same two seeds with the same actor
    assert float(evals[-1][1]) == pytest.approx(report["mean_return"])
    from test_gail_scripts import scalars

    assert len(scalars(tested)["eval/normalized_return"]) == 3


def test_fixed_and_adaptive_share_their_randomness_until_w_differs(tiny_experts):
    folder = tiny_experts(LL)
    run_script(folder, "td3_sac_gail_fixed.py", *RUN, "--exp-name", "fixed")
    run_script(folder, "td3_sac_gail_adaptive.py", *RUN, "--adapt-window", 100, "--adaptation-rate", 0, "--exp-name", "still")
    run_script(folder, "td3_sac_gail_adaptive.py", *RUN, "--adapt-window", 100, "--exp-name", "moving")
    fixed, still, moving = (csv_rows(only_run(folder, name) / "episodes.csv") for name in ("fixed", "still", "moving"))
    assert still == fixed  # the controller's scoring drew its noise from its own generator
    assert moving != fixed


def test_eval_json_and_the_report_hold_the_expert_policy_yardstick(tiny_experts, tmp_path):
    import shutil

    import evaluate

    folder = tmp_path / "run"
    shutil.copytree(tiny_experts(LL), folder, ignore=shutil.ignore_patterns("runs"))
    expert_mean = float(np.load(folder / "experts" / f"{LL}.npz")["episode_returns"].mean())
    (folder / "experts" / LL).mkdir(exist_ok=True)
    yardstick = {"expert_mean_return": expert_mean, "returns": [expert_mean + 1.0, expert_mean - 3.0], "seed": 7}
    (folder / "experts" / LL / "eval.json").write_text(json.dumps(yardstick))
    run_script(folder, "td3_sac_gail_fixed.py", *RUN, "--eval-every", 0)
    report = json.loads(next((folder / "runs").glob("*/eval.json")).read_text())
    assert report["expert_policy"]["expert_surpassing_rate"] == 50.0 and report["expert_policy"]["seed"] == 7
    assert report["expert_policy"]["mean_return"] == pytest.approx(expert_mean - 1.0)

    from common.report import ReportArgs, report

    written, _ = report(ReportArgs(runs=str(folder / "runs"), out=str(tmp_path / "report")))
    table = (tmp_path / "report" / "summary.md").read_text()
    assert "| expert policy | 1 |" in table and "50.0 ± 0.0" in table
    assert "test_return_by_config.png" not in written and "training_return_by_config.png" in written
    assert "exploration_weight_per_seed.png" not in written  # the fixed script has no controller

    # runs that copied two different tests of the expert (one redone between them): each distinct test is
    # one sample of the row, however many runs carry it
    run = next((folder / "runs").glob("*/"))
    for copy, returns in (("same", yardstick["returns"]), ("redone", [expert_mean + 3.0, expert_mean + 1.0])):
        shutil.copytree(run, folder / "runs" / copy)
        redone = json.loads((folder / "runs" / copy / "eval.json").read_text())
        redone["expert_policy"]["returns"] = returns
        (folder / "runs" / copy / "eval.json").write_text(json.dumps(redone))
    report(ReportArgs(runs=str(folder / "runs"), out=str(tmp_path / "report2")))
    row = next(line for line in (tmp_path / "report2" / "summary.md").read_text().splitlines() if "| expert policy |" in line)
    mean = f"{expert_mean + 0.5:.1f} ± 1.5"  # the means of the two tests: expert_mean - 1 and expert_mean + 2
    assert row.startswith(f"| {LL} | expert policy | 2 | {mean} | 75.0 ± 25.0 |"), row

    # measured against another R_e, the yardstick is not this run's
    assert evaluate.expert_policy_report(str(folder / "experts" / f"{LL}.npz"), expert_mean + 5.0) is None
    assert evaluate.expert_policy_report(str(tmp_path / "elsewhere.npz"), expert_mean) is None


def test_the_progress_line_has_the_total_and_the_time_left(monkeypatch):
    """Output that is not a terminal (a log) gets plain lines: step / total, steps/s and the time left, read
    off the recent rate: a fast start (random steps before learning starts) does not shorten it for long."""
    import contextlib
    import io

    from common import experiment

    clock = [1000.0]
    monkeypatch.setattr(experiment.time, "time", lambda: clock[0])
    console = experiment.Progress(300_000, 0, "[x] ", window=300.0)
    assert console.bar is None and not console.due()

    def line_at(seconds: float, step: int) -> str:
        clock[0] += seconds
        assert console.due()
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            console(step, "3 episodes")
        return out.getvalue().strip()

    # 10k random steps in 10 s: 1000 steps/s, 290k left at that rate
    assert line_at(10, 10_000) == "[x] step 10000/300000 | 1000 steps/s | 3 episodes | left 00:04:50"
    for k in range(1, 61):  # then 30 steps/s for 10 minutes
        line = line_at(10, 10_000 + 300 * k)
    # the window has left the fast start behind: 272k steps at 30 steps/s (the average since the start, 46,
    # would give 1:38)
    assert line == "[x] step 28000/300000 | 30 steps/s | 3 episodes | left 02:31:07", line
    console.total = 5_000_000  # more than a day left is written in hours, not wrapped at 24
    assert line_at(10, 28_300).endswith("| 30 steps/s | 3 episodes | left 46:02:03")
