"""--expert-episodes and --expert-subsample: scarcer experts, on files whose episodes are known."""

import json

import numpy as np
import pytest
from conftest import assert_input_error, only_run, run_checks_only, run_script

from common.expert_data import keep_expert_subset, load_experts
from common.files import InputError


def known_experts(lengths=(7, 5, 6), terminated=(False, True, False)):
    """Episode i's transitions have observation i * 100 + t, so a kept transition names its episode and step."""
    obs = np.concatenate([[[i * 100 + t] for t in range(n)] for i, n in enumerate(lengths)]).astype(np.float32)
    ends = np.concatenate([[t == n - 1 and terminated[i] for t in range(n)] for i, n in enumerate(lengths)])
    return {"observations": obs, "actions": obs / 1000, "next_observations": obs + 1, "terminations": ends.astype(np.float32),
            "episode_returns": np.array([10.0, 20.0, 60.0]), "episode_lengths": np.array(lengths),
            "episode_starts": np.concatenate([[0], np.cumsum(lengths)[:-1]])}


def test_the_first_n_episodes_and_their_mean_return():
    subset = keep_expert_subset(known_experts(), episodes=2)
    assert subset["observations"][:, 0].tolist() == [*range(7), *range(100, 105)]
    assert subset["episode_returns"].mean() == 15.0 and subset["episode_lengths"].tolist() == [7, 5]


def test_every_kth_step_from_an_offset_per_episode_and_the_terminal_step_kept():
    subset = keep_expert_subset(known_experts(), subsample=3, seed=4)
    steps = subset["observations"][:, 0].astype(int)
    for episode, length in enumerate((7, 5, 6)):
        kept = [s % 100 for s in steps if s // 100 == episode]
        offset = kept[0]
        regular = list(range(offset, length, 3))
        assert 0 <= offset < 3 and kept[: len(regular)] == regular
        assert kept[len(regular):] == ([length - 1] if episode == 1 and regular[-1] != length - 1 else [])
    assert subset["episode_lengths"].sum() == len(steps) and subset["episode_returns"].tolist() == [10.0, 20.0, 60.0]
    assert subset["terminations"].sum() == 1  # the terminated episode keeps its end, which s_abs follows
    offsets = {tuple(keep_expert_subset(known_experts(), subsample=3, seed=seed)["episode_lengths"]) for seed in range(20)}
    assert len(offsets) > 1  # the offsets are drawn, not fixed


def test_one_subsampled_trajectory_is_a_valid_experts_file(tmp_path):
    subset = keep_expert_subset(known_experts(lengths=(45, 5, 6)), episodes=1, subsample=20, seed=0)
    assert subset["observations"].shape[0] in (2, 3)
    path = tmp_path / "one.npz"
    np.savez(path, **subset)
    assert load_experts(str(path))["observations"].shape[0] == subset["observations"].shape[0]


@pytest.mark.parametrize("episodes, subsample, words", [(4, 1, "holds 3 episode"), (-1, 1, ">= 0"), (0, 0, ">= 1")])
def test_bad_subsets_are_refused(episodes, subsample, words):
    with pytest.raises(InputError, match=words):
        keep_expert_subset(known_experts(), episodes, subsample)


@pytest.mark.parametrize("script", ["td3_sac_gail_fixed.py", "ppo_gail.py"])
def test_a_run_on_one_expert_episode_records_it_and_scores_against_its_return(tiny_experts, script):
    folder = tiny_experts("Hopper-v5")
    experts = np.load(folder / "experts" / "Hopper-v5.npz")
    short = {"td3_sac_gail_fixed.py": ("--learning-starts", 50, "--batch-size", 32, "--total-timesteps", 100),
             "ppo_gail.py": ("--num-steps", 64, "--num-minibatches", 2, "--update-epochs", 1, "--total-timesteps", 64)}[script]
    name = f"one_episode_{script[:-3]}"
    run_script(folder, script, "--env-id", "Hopper-v5", *short, "--eval-every", 0, "--eval-episodes", 1, "--torch-threads", 1,
               "--expert-episodes", 1, "--expert-subsample", 2, "--exp-name", name)
    run_dir = only_run(folder, name)
    config = json.loads((run_dir / "config.json").read_text())
    assert config["expert_episodes"] == 1 and config["expert_subsample"] == 2
    assert json.loads((run_dir / "eval.json").read_text())["expert_mean_return"] == pytest.approx(experts["episode_returns"][0])
    assert_input_error(run_checks_only(folder, script, "--env-id", "Hopper-v5", "--expert-episodes", 9), "--expert-episodes 9")
