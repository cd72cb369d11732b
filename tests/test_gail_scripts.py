"""td3_sac_gail_fixed.py and td3_sac_gail_adaptive.py end to end on all four environments."""

import csv
import json
import math
import os

import numpy as np
import pytest
import torch
from conftest import ROOT, assert_input_error, run_checks_only, run_script
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

ENVS = ["Hopper-v5", "HalfCheetah-v5", "Walker2d-v5", "LunarLanderContinuous-v3"]
# HalfCheetah never terminates, so its run lasts past its first 1000-step episode
BUDGET = {"HalfCheetah-v5": (1100, 800)}  # total_timesteps, learning_starts; default (400, 100)
SHORT_RUN = ("--batch-size", 64, "--eval-episodes", 2, "--torch-threads", 1)
WINDOW = 50
COMMON_SCALARS = {
    "charts/episodic_return", "charts/episodic_length", "charts/SPS", "losses/qf_loss", "losses/actor_loss",
    "losses/disc_loss", "disc/expert_accuracy", "disc/policy_accuracy", "rewards/imitation",
    "rewards/exploration", "rewards/learning_signal", "charts/exploration_weight",
}  # fmt: skip


def scalars(run_dir):
    accumulator = EventAccumulator(str(run_dir))
    accumulator.Reload()
    return {tag: [event.value for event in accumulator.Scalars(tag)] for tag in accumulator.Tags()["scalars"]}


def run_gail(script, env_id, tiny_experts):
    folder = tiny_experts(env_id)
    total, learning_starts = BUDGET.get(env_id, (400, 100))
    flags = (*SHORT_RUN, "--total-timesteps", total, "--learning-starts", learning_starts)
    if script.endswith("adaptive.py"):
        flags += ("--adapt-window", WINDOW)
    result = run_script(folder, script, "--env-id", env_id, "--exp-name", f"test_{script[:-3]}", *flags)
    run_dirs = sorted((folder / "runs").glob(f"{env_id}__test_{script[:-3]}__1__*"))
    return result, run_dirs[-1], folder


@pytest.mark.parametrize("env_id", ENVS)
@pytest.mark.parametrize("script", ["td3_sac_gail_fixed.py", "td3_sac_gail_adaptive.py"])
def test_a_short_run_writes_every_output(tiny_experts, script, env_id):
    result, run_dir, folder = run_gail(script, env_id, tiny_experts)
    adaptive = script.endswith("adaptive.py")
    config = json.loads((run_dir / "config.json").read_text())
    total, learning_starts = BUDGET.get(env_id, (400, 100))
    assert config["env_id"] == env_id and config["total_timesteps"] == total
    experts = np.load(folder / "experts" / f"{env_id}.npz")
    goal_reaching = experts["terminations"].sum() > 0.5 * len(experts["episode_returns"])  # the rule reads the data, not the name
    assert (config["reward_type"], config["absorbing_states"]) == (("airl", False) if goal_reaching else ("gail", True))

    logged = scalars(run_dir)
    expected = COMMON_SCALARS | ({"adapt/progress", "adapt/signal", "adapt/exploration_weight"} if adaptive else set())
    assert expected <= set(logged), expected - set(logged)
    for tag, values in logged.items():
        assert all(math.isfinite(v) for v in values), tag
    for tag in ("disc/expert_accuracy", "disc/policy_accuracy"):
        assert all(0 <= v <= 1 for v in logged[tag])
    weights = logged["charts/exploration_weight"]
    if adaptive:
        assert len(logged["adapt/progress"]) == (total - learning_starts) // WINDOW - 1  # every K steps once 2K exist
        assert all(-1 <= g <= 1 for g in logged["adapt/signal"])
        assert all(0.0 <= w <= 0.5 for w in weights)
        updated = [0.1, *logged["adapt/exploration_weight"]]  # w_0, then w after each controller update
        assert all(0.0 <= w <= 0.5 for w in updated)
        assert max(abs(b - a) for a, b in zip(updated, updated[1:])) <= 0.01 + 1e-6
    else:
        assert weights == pytest.approx([0.1] * len(weights))

    with open(run_dir / "episodes.csv") as file:
        rows = list(csv.DictReader(file))
    assert [int(r["episode"]) for r in rows] == list(range(1, len(rows) + 1))
    assert len(rows) >= 1 and sum(int(r["length"]) for r in rows) <= total
    steps = [int(r["global_step"]) for r in rows]
    assert steps == sorted(steps) and all(math.isfinite(float(r["return"])) for r in rows)
    assert all((0.0 <= float(r["exploration_weight"]) <= 0.5) for r in rows)
    # env returns in the csv match the tensorboard scalar
    np.testing.assert_allclose([float(r["return"]) for r in rows], logged["charts/episodic_return"], rtol=1e-5)

    model = torch.load(run_dir / "model.pt", weights_only=False)
    assert {"actor", "qf", "discriminator", "disc_input_mean", "disc_input_std", "args"} <= set(model)
    assert all(torch.isfinite(v).all() for v in model["actor"].values())

    report = json.loads((run_dir / "eval.json").read_text())
    meta = json.loads((folder / "experts" / f"{env_id}.json").read_text())
    assert report["episodes"] == 2 and len(report["returns"]) == 2
    assert report["expert_mean_return"] == pytest.approx(meta["expert_mean_return"])
    assert 0 <= report["expert_surpassing_rate"] <= 100 and report["reward_sd"] >= 0
    assert report["mean_return"] == pytest.approx(np.mean(report["returns"]))
    # the training wall time in seconds, for the report's time to expert (generous: CI shares its cores)
    assert 0 < report["train_time_s"] < 3600
    assert "P_E" in result.stdout


def test_total_episodes_stops_after_n_episodes(tiny_experts):
    folder = tiny_experts("Hopper-v5")
    run_script(folder, "td3_sac_gail_fixed.py", "--env-id", "Hopper-v5", "--exp-name", "episodes", "--total-episodes", 12,
               "--learning-starts", 100, "--batch-size", 64, "--eval-episodes", 0, "--torch-threads", 1)  # fmt: skip
    run_dir = sorted((folder / "runs").glob("Hopper-v5__episodes__1__*"))[-1]
    with open(run_dir / "episodes.csv") as file:
        assert len(list(csv.DictReader(file))) == 12
    assert not (run_dir / "eval.json").exists()


def test_the_gp_frequency_acts_on_the_discriminator_through_the_penalty_alone(tiny_experts):
    folder = tiny_experts("LunarLanderContinuous-v3")

    def discriminator_after(name, *flags):
        run_script(folder, "td3_sac_gail_fixed.py", "--env-id", "LunarLanderContinuous-v3", "--exp-name", name,
                   "--total-timesteps", 160, "--learning-starts", 100, *SHORT_RUN[:2], "--eval-episodes", 0,
                   "--torch-threads", 1, *flags)  # fmt: skip
        run_dir = sorted((folder / "runs").glob(f"LunarLanderContinuous-v3__{name}__1__*"))[-1]
        state = torch.load(run_dir / "model.pt", weights_only=False)["discriminator"]
        return torch.cat([value.reshape(-1) for value in state.values()])

    every, lazy = discriminator_after("gp_every", "--gp-frequency", 1), discriminator_after("gp_lazy", "--gp-frequency", 2)
    assert not torch.equal(every, lazy)  # the penalty on every update against every second one
    off_every = discriminator_after("off_every", "--gradient-penalty", 0, "--gp-frequency", 1)
    off_lazy = discriminator_after("off_lazy", "--gradient-penalty", 0, "--gp-frequency", 2)
    assert torch.equal(off_every, off_lazy) and not torch.equal(off_every, every)


INVALID = {
    "--min-weight 0.6 --max-weight 0.5": "--min-weight",
    "--exploration-weight 0.7": "--exploration-weight",
    "--max-weight-change 0": "--max-weight-change",
    "--max-weight-change -0.1": "--max-weight-change",
    "--adapt-window 0": "--adapt-window",
    "--target-progress 0": "--target-progress",
    "--target-progress inf": "--target-progress",
    "--adaptation-rate -0.05": "--adaptation-rate",
    "--adaptation-rate nan": "--adaptation-rate",
    "--min-weight -0.1": "--min-weight",
    "--max-weight 1.5": "--max-weight",
    "--alpha -0.1": "--alpha",
    "--gp-frequency 0": "--gp-frequency",
    "--alpha inf": "--alpha",
    "--seed -1": "--seed",
    "--policy-lr -1": "--policy-lr",
    "--disc-lr nan": "--disc-lr",
    "--hidden-dim 0": "--hidden-dim",
    "--target-noise -0.2": "--target-noise",
}


@pytest.mark.parametrize("flags", list(INVALID))
def test_invalid_controller_settings_are_rejected_before_training(tmp_path, flags):
    result = run_checks_only(tmp_path, "td3_sac_gail_adaptive.py", *flags.split())
    assert_input_error(result, INVALID[flags])
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize("script", ["td3_sac_gail_fixed.py", "td3_sac_gail_adaptive.py"])
def test_missing_experts_file_names_the_command_that_makes_it(tmp_path, script):
    # InvertedPendulum-v5 has no shipped experts, here or beside the scripts
    result = run_checks_only(tmp_path, script, "--env-id", "InvertedPendulum-v5")
    assert_input_error(result, "experts/InvertedPendulum-v5.npz", "python generate_experts.py --env-id InvertedPendulum-v5")
    result = run_checks_only(tmp_path, script, "--env-id", "Walker2d-v5", "--expert-path", "elsewhere/Walker2d-v5.npz")
    assert_input_error(result, "python generate_experts.py --env-id Walker2d-v5 --output-dir elsewhere")
    assert not (tmp_path / "runs").exists()


def test_a_run_from_another_folder_finds_the_shipped_experts(tmp_path):
    run_script(tmp_path, "td3_sac_gail_fixed.py", "--env-id", "Hopper-v5", "--total-timesteps", 5, "--eval-episodes", 0, "--eval-every", 0)
    (run_dir,) = (tmp_path / "runs").iterdir()
    config = json.loads((run_dir / "config.json").read_text())
    assert config["expert_path"] == os.path.join(ROOT, "experts", "Hopper-v5.npz")


def test_experts_of_another_env_are_rejected(tmp_path, tiny_experts):
    hopper = tiny_experts("Hopper-v5") / "experts" / "Hopper-v5.npz"
    result = run_checks_only(tmp_path, "td3_sac_gail_adaptive.py", "--env-id", "HalfCheetah-v5", "--expert-path", hopper)
    assert_input_error(result, "Hopper-v5.npz", "dimension")
    assert not (tmp_path / "runs").exists()


def test_experts_of_another_env_with_the_same_spaces_are_rejected_by_their_json(tmp_path):
    """HalfCheetah and Walker2d share their spaces (17 and 6): the sidecar's env_id tells them apart."""
    cheetah = os.path.join(ROOT, "experts", "HalfCheetah-v5.npz")
    result = run_checks_only(tmp_path, "td3_sac_gail_fixed.py", "--env-id", "Walker2d-v5", "--expert-path", cheetah)
    assert_input_error(result, "HalfCheetah-v5.npz", "made for HalfCheetah-v5", "not Walker2d-v5")
    assert not (tmp_path / "runs").exists()


def test_a_replay_buffer_too_large_for_memory_is_one_line(tmp_path, tiny_experts):
    hopper = tiny_experts("Hopper-v5") / "experts" / "Hopper-v5.npz"
    result = run_script(tmp_path, "td3_sac_gail_fixed.py", "--expert-path", hopper, "--buffer-size", 10**12, check=False)
    assert_input_error(result, "--buffer-size", "does not fit in memory")


def test_the_rl_rung_runs_on_its_own(tmp_path):
    """td3_sac.py, the ladder's first rung, as a user runs it: the env reward, a test on it, a resume; alpha
    tuned as SAC tunes it (--autotune, as generate_experts.py trains the experts)."""
    flags = ("--env-id", "LunarLanderContinuous-v3", "--total-timesteps", 400, "--learning-starts", 100, "--batch-size", 32,
             "--eval-episodes", 2, "--eval-every", 200, "--eval-every-episodes", 1, "--torch-threads", 1, "--autotune")
    run_script(tmp_path, "td3_sac.py", *flags)
    (run_dir,) = (tmp_path / "runs").iterdir()
    report = json.loads((run_dir / "eval.json").read_text())
    assert report["episodes"] == 2 and math.isfinite(report["mean_return"]) and "expert_surpassing_rate" not in report
    with open(run_dir / "episodes.csv") as file:
        assert next(csv.reader(file)) == ["episode", "global_step", "return", "length"]
    with open(run_dir / "evals.csv") as file:
        assert [row[0] for row in csv.reader(file)][1:] == ["200", "400"]
    logged = scalars(run_dir)
    alphas = logged["losses/alpha"]
    assert all(0 < a < 1 for a in alphas) and len(set(alphas)) > 1  # SAC's tuned alpha moves
    run_script(tmp_path, "td3_sac.py", "--resume", run_dir, "--total-timesteps", 500)
    assert torch.load(run_dir / "checkpoint.pt", weights_only=False)["global_step"] == 500
