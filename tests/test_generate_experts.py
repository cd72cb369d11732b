"""generate_experts.py end to end: the dataset it writes, resume, bad input and episode boundaries."""

import csv
import json
import shutil

import gymnasium as gym
import numpy as np
import pytest
import torch
from conftest import TINY_EXPERT_FLAGS, assert_input_error, run_checks_only, run_script

import generate_experts
from common.envs import derived_seeds
from common.expert_data import EXPERT_KEYS, load_experts


@pytest.mark.parametrize("env_id", ["Hopper-v5", "LunarLanderContinuous-v3"])
def test_writes_a_dataset_that_matches_its_json_and_env(tiny_experts, env_id):
    folder = tiny_experts(env_id)
    env = gym.make(env_id)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    data = load_experts(str(folder / "experts" / f"{env_id}.npz"), obs_dim, act_dim)
    meta = json.loads((folder / "experts" / f"{env_id}.json").read_text())

    assert data["observations"].shape[1] == obs_dim and data["actions"].shape[1] == act_dim
    assert np.all(data["actions"] >= env.action_space.low) and np.all(data["actions"] <= env.action_space.high)
    assert meta["env_id"] == env_id
    assert meta["seeds"] == [1] and meta["per_seed"][0]["total_timesteps"] == 300
    assert meta["num_transitions"] == len(data["observations"]) == data["episode_lengths"].sum()
    assert meta["selected_returns"] == pytest.approx(data["episode_returns"].tolist())
    assert meta["expert_mean_return"] == pytest.approx(data["episode_returns"].mean())
    assert meta["expert_return_sd"] == pytest.approx(data["episode_returns"].std())
    # top-k: the selected returns are the best of the seed's rollouts, best first
    rollouts = sorted(meta["per_seed"][0]["rollout_returns"], reverse=True)
    assert meta["selected_returns"] == pytest.approx(rollouts[:2])
    assert {"gymnasium", "mujoco", "torch"} <= set(meta["versions"]) and "generate_experts.py" in meta["command"]
    # a stored episode's rewards add up to its return: replay its actions in the seeded env
    first = meta["selected"][0]
    obs, _ = env.reset(seed=derived_seeds(first["seed"], "rollout", first["episode"] + 1)[-1])
    np.testing.assert_allclose(obs, data["observations"][0], atol=1e-5)
    total = sum(env.step(a)[1] for a in data["actions"][: data["episode_lengths"][0]])
    assert total == pytest.approx(data["episode_returns"][0], rel=1e-3, abs=1e-2)
    # the shipped actor checkpoint and the per-seed run folder
    checkpoint = torch.load(folder / "experts" / env_id / "model.pt", weights_only=True)
    assert checkpoint["args"]["env_id"] == env_id and "actor" in checkpoint
    run_dir = folder / "runs" / "experts" / env_id / "seed_1"
    assert (run_dir / "checkpoint.pt").exists() and list(run_dir.glob("events.out.tfevents.*"))


def test_resume_skips_a_finished_seed(tiny_experts):
    folder = tiny_experts("LunarLanderContinuous-v3")
    finished = folder / "runs" / "experts" / "LunarLanderContinuous-v3" / "seed_1" / "checkpoint.pt"
    before = finished.stat().st_mtime_ns
    result = run_script(folder, "generate_experts.py", "--env-id", "LunarLanderContinuous-v3", *TINY_EXPERT_FLAGS[2:],
                        "--num-seeds", 2, "--overwrite")  # fmt: skip
    assert "seed 1] already trained and rolled out: skipped" in result.stdout
    assert finished.stat().st_mtime_ns == before
    meta = json.loads((folder / "experts" / "LunarLanderContinuous-v3.json").read_text())
    assert meta["seeds"] == [1, 2] and len(meta["per_seed"]) == 2


def test_a_rerun_with_other_learning_settings_does_not_reuse_the_seeds(tiny_experts):
    folder = tiny_experts("LunarLanderContinuous-v3")
    flags = ("--env-id", "LunarLanderContinuous-v3", *TINY_EXPERT_FLAGS, "--overwrite", "--output-dir", "other")
    result = run_script(folder, "generate_experts.py", *flags, "--alpha", 0.5, check=False)
    assert_input_error(result, "seed_1/model.pt", "trained with --alpha 0.2", "--exp-name")
    assert not (folder / "other").exists()


@pytest.mark.parametrize("damage", ["junk rollouts", "no model"])
def test_a_damaged_seed_folder_is_one_line(tiny_experts, tmp_path, damage):
    shutil.copytree(tiny_experts("LunarLanderContinuous-v3") / "runs", tmp_path / "runs")
    run_dir = tmp_path / "runs" / "experts" / "LunarLanderContinuous-v3" / "seed_1"
    if damage == "junk rollouts":
        (run_dir / "rollouts.npz").write_bytes(b"junk")
    else:
        (run_dir / "model.pt").unlink()
    result = run_script(tmp_path, "generate_experts.py", "--env-id", "LunarLanderContinuous-v3", *TINY_EXPERT_FLAGS, check=False)
    assert_input_error(result, "seed_1/rollouts.npz" if damage == "junk rollouts" else "seed_1/model.pt", "delete")


def test_unknown_env_id(tmp_path):
    result = run_checks_only(tmp_path, "generate_experts.py", "--env-id", "NoSuchEnv-v0")
    assert_input_error(result, "--env-id", "NoSuchEnv-v0")


def test_existing_experts_file_is_not_overwritten(tmp_path):
    (tmp_path / "experts").mkdir()
    existing = tmp_path / "experts" / "Hopper-v5.npz"
    existing.write_bytes(b"keep me")
    result = run_checks_only(tmp_path, "generate_experts.py", "--env-id", "Hopper-v5", *TINY_EXPERT_FLAGS)
    assert_input_error(result, "experts/Hopper-v5.npz", "--overwrite")
    assert existing.read_bytes() == b"keep me"
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize("flag, value", [("--num-seeds", 0), ("--seed", -1), ("--hidden-dim", 0), ("--q-lr", "nan"), ("--alpha", "inf")])
def test_bad_flag_value(tmp_path, flag, value):
    result = run_checks_only(tmp_path, "generate_experts.py", flag, value)
    assert_input_error(result, flag)


def replay_buffer_after(tmp_path, env_id, steps, *flags):
    """Run random actions only (learning never starts) and return the saved replay buffer and episode lengths."""
    run_script(tmp_path, "generate_experts.py", "--env-id", env_id, "--num-seeds", 1, "--total-timesteps", steps,
               "--learning-starts", steps + 1, "--rollout-episodes", 1, "--num-expert-episodes", 1, *flags)  # fmt: skip
    run_dir = tmp_path / "runs" / "experts" / env_id / "seed_1"
    buffer = torch.load(run_dir / "checkpoint.pt", weights_only=False)["replay_buffer"]
    with open(run_dir / "episodes.csv") as file:
        lengths = [int(row["length"]) for row in csv.DictReader(file)]
    return {key: value.numpy() if torch.is_tensor(value) else value for key, value in buffer.items()}, lengths


def test_truncation_is_not_termination_and_no_transition_crosses_a_reset(tmp_path):
    # HalfCheetah never terminates: its episodes are truncated at 1000 steps by the time limit
    buffer, lengths = replay_buffer_after(tmp_path, "HalfCheetah-v5", 1100)
    assert lengths == [1000] and buffer["size"] == 1100
    assert not buffer["terminations"].any()  # the truncated step keeps its bootstrap
    continuing = np.ones(1099, dtype=bool)
    continuing[999] = False  # transition 999 is the last of episode 1; 1000 starts episode 2
    np.testing.assert_array_equal(buffer["obs"][1:][continuing], buffer["next_obs"][:-1][continuing])
    assert not np.allclose(buffer["obs"][1000], buffer["next_obs"][999])
    # episode 1 starts from reset(seed), episode 2 from the next reset of the same generator
    env = gym.make("HalfCheetah-v5")
    np.testing.assert_allclose(buffer["obs"][0], env.reset(seed=1)[0], atol=1e-6)
    np.testing.assert_allclose(buffer["obs"][1000], env.reset()[0], atol=1e-6)


def test_termination_ends_the_episode_and_the_bootstrap(tmp_path):
    # random actions make Hopper fall within a few dozen steps: real terminations
    buffer, lengths = replay_buffer_after(tmp_path, "Hopper-v5", 300, "--reseed-every", 2)
    ends = np.cumsum(lengths) - 1  # index of each finished episode's last transition
    assert len(lengths) >= 3 and all(length < 1000 for length in lengths)
    expected = np.zeros(buffer["size"], dtype=bool)
    expected[ends] = True
    np.testing.assert_array_equal(buffer["terminations"].astype(bool), expected)
    for end in ends[ends < buffer["size"] - 1]:
        assert not np.allclose(buffer["obs"][end + 1], buffer["next_obs"][end])
    # reseed protocol: with --reseed-every 2, episode 3 starts from the first seed of the reseed stream
    env = gym.make("Hopper-v5")
    np.testing.assert_allclose(buffer["obs"][ends[1] + 1], env.reset(seed=derived_seeds(1, "reseed", 1)[0])[0], atol=1e-6)


def test_load_experts_accepts_other_tools_dtypes(tmp_path):
    lengths = np.array([3, 2])
    path = tmp_path / "foreign.npz"
    np.savez(path, observations=np.zeros((5, 4)), actions=np.zeros((5, 2)), next_observations=np.ones((5, 4)),
             terminations=np.array([0, 0, 1, 0, 0]), episode_returns=np.array([1, 2]),
             episode_lengths=lengths.astype(np.float64), episode_starts=np.array([0, 3], dtype=np.int32))  # fmt: skip
    data = load_experts(str(path), 4, 2)
    assert set(data) == set(EXPERT_KEYS) and data["observations"].dtype == np.float32
    assert data["episode_lengths"].dtype == np.int64 and data["terminations"].tolist() == [0, 0, 1, 0, 0]


def test_rerunning_a_finished_command_says_so_and_changes_nothing(tmp_path):
    """"Rerun the same command" is the resume rule, so a rerun after it finished must succeed; another
    command must still not write over the files without --overwrite."""
    flags = ("--env-id", "LunarLanderContinuous-v3", *TINY_EXPERT_FLAGS)
    run_script(tmp_path, "generate_experts.py", *flags)
    npz = tmp_path / "experts" / "LunarLanderContinuous-v3.npz"
    before = npz.stat().st_mtime_ns
    result = run_script(tmp_path, "generate_experts.py", *flags, "--workers", 1)  # how it runs may differ
    assert "already made by this command" in result.stdout and npz.stat().st_mtime_ns == before
    result = run_script(tmp_path, "generate_experts.py", *flags, "--rollout-episodes", 3, check=False)
    assert_input_error(result, "LunarLanderContinuous-v3.npz", "exists; pass --overwrite")


def test_a_target_return_stops_each_seed_at_its_first_check_that_reaches_it(tmp_path):
    """A medium expert: checks every 150 steps; a target below any return stops at the first check, and the
    set is written under its own name with the target in its json."""
    run_script(tmp_path, "generate_experts.py", "--env-id", "LunarLanderContinuous-v3", "--num-seeds", 1, "--total-timesteps", 600,
               "--learning-starts", 100, "--batch-size", 32, "--rollout-episodes", 2, "--num-expert-episodes", 2, "--torch-threads", 1,
               "--target-return", -1e9, "--check-every", 150, "--name", "LunarLanderContinuous-v3-medium", "--exp-name", "medium")
    meta = json.loads((tmp_path / "experts" / "LunarLanderContinuous-v3-medium.json").read_text())
    assert meta["target_return"] == -1e9 and meta["per_seed"][0]["total_timesteps"] == 150
    assert (tmp_path / "experts" / "LunarLanderContinuous-v3-medium" / "model.pt").exists()
    assert not (tmp_path / "experts" / "LunarLanderContinuous-v3.npz").exists()
    data = load_experts(str(tmp_path / "experts" / "LunarLanderContinuous-v3-medium.npz"), env_id="LunarLanderContinuous-v3")
    assert data["episode_returns"].mean() == pytest.approx(meta["expert_mean_return"])


def test_a_target_never_reached_trains_to_the_budget_in_checks(tmp_path):
    result = run_script(tmp_path, "generate_experts.py", "--env-id", "LunarLanderContinuous-v3", "--num-seeds", 1, "--total-timesteps", 500,
                        "--learning-starts", 100, "--batch-size", 32, "--rollout-episodes", 1, "--num-expert-episodes", 1,
                        "--torch-threads", 1, "--target-return", 1e9, "--check-every", 300, "--exp-name", "never")
    assert "rollouts at 300 steps" in result.stdout and "rollouts at 500 steps" in result.stdout
    assert json.loads((tmp_path / "experts" / "LunarLanderContinuous-v3.json").read_text())["per_seed"][0]["total_timesteps"] == 500


def test_experts_no_better_than_random_get_a_warning_and_the_floor_is_recorded(tmp_path):
    """A few hundred steps of training give a 'LunarLander expert' that crashes like a random policy."""
    result = run_script(tmp_path, "generate_experts.py", "--env-id", "LunarLanderContinuous-v3", *TINY_EXPERT_FLAGS, "--exp-name", "weak")
    meta = json.loads((tmp_path / "experts" / "LunarLanderContinuous-v3.json").read_text())
    import evaluate

    assert meta["random_return"] == pytest.approx(evaluate.random_policy_return("LunarLanderContinuous-v3", 1))
    weak = not generate_experts.clearly_above_random(meta["expert_mean_return"], meta["random_return"])
    assert ("not clearly above a uniform random policy" in result.stderr) == weak


def test_clearly_above_random_needs_a_margin_of_a_tenth():
    assert generate_experts.clearly_above_random(-150.0, -180.0) and not generate_experts.clearly_above_random(-170.0, -180.0)
    assert generate_experts.clearly_above_random(2.0, 0.0) and not generate_experts.clearly_above_random(0.05, 0.0)
    assert not generate_experts.clearly_above_random(-200.0, -180.0)  # worse than random


def test_the_validation_learner_writes_a_set_the_imitators_read_with_its_random_floor(tmp_path):
    """benchmarks/validation_experts.py: a deterministic-actor TD3 whose set is in the experts contract, its json
    with R_random (the normalised return's floor), the episodes its rollouts ran."""
    import evaluate

    run_script(tmp_path, "benchmarks/validation_experts.py", "--env-id", "LunarLanderContinuous-v3", "--total-timesteps", 300,
               "--learning-starts", 100, "--batch-size", 32, "--rollout-episodes", 2, "--run-dir", tmp_path / "runs")
    meta = json.loads((tmp_path / "experts" / "validation" / "LunarLanderContinuous-v3.json").read_text())
    data = load_experts(str(tmp_path / "experts" / "validation" / "LunarLanderContinuous-v3.npz"), 8, 2)
    assert meta["random_return"] == pytest.approx(evaluate.random_policy_return("LunarLanderContinuous-v3", 201))
    assert meta["rollout_returns"] == pytest.approx(data["episode_returns"].tolist()) and len(data["episode_returns"]) == 2
    assert meta["expert_mean_return"] == pytest.approx(data["episode_returns"].mean())
