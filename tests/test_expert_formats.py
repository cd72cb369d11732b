"""Expert data in the field's common formats, each on a small file built here, read by the one loader."""

import numpy as np
import pytest

from common.expert_data import load_experts
from common.files import InputError


def two_episodes():
    """Episode 0: 3 steps, truncated; episode 1: 2 steps, terminated. Observation rows are 10 * episode + step."""
    obs = np.array([[0.0, 0], [1, 0], [2, 0], [10, 0], [11, 0]], dtype=np.float32)
    final = np.array([[3.0, 0], [12, 0]], dtype=np.float32)  # each episode's last s'
    next_obs = np.concatenate([obs[1:3], final[:1], obs[4:], final[1:]])
    return obs, next_obs, np.full((5, 1), 0.5, np.float32), np.array([1.0, 1, 1, 2, 2])


def check(data, next_obs_known=True):
    obs, next_obs, _, _ = two_episodes()
    assert data["episode_starts"].tolist() == [0, 3] and data["episode_lengths"].tolist() == [3, 2]
    assert data["episode_returns"].tolist() == [3.0, 4.0]
    np.testing.assert_array_equal(data["observations"], obs)
    if next_obs_known:
        np.testing.assert_array_equal(data["next_observations"], next_obs)
    else:  # derived within episodes; each last step repeats its s
        np.testing.assert_array_equal(data["next_observations"], obs[[1, 2, 2, 4, 4]])


def test_stable_baselines_keys(tmp_path, capsys):
    obs, _, actions, rewards = two_episodes()
    np.savez(tmp_path / "sb.npz", obs=obs, actions=actions, rewards=rewards, episode_returns=np.array([3.0, 4.0]),
             episode_starts=np.array([True, False, False, True, False]))
    data = load_experts(str(tmp_path / "sb.npz"), 2, 1)
    check(data, next_obs_known=False)
    assert data["terminations"].sum() == 0 and "time limit" in capsys.readouterr().err  # the format has no termination flags


def test_imitation_keys_find_a_truncated_trajectory_by_its_discontinuity(tmp_path):
    obs, next_obs, actions, rewards = two_episodes()
    dones = np.array([False, False, False, False, True])  # imitation marks a true end only: episode 0 was truncated
    np.savez(tmp_path / "imitation.npz", obs=obs, acts=actions, next_obs=next_obs, dones=dones, rews=rewards)
    data = load_experts(str(tmp_path / "imitation.npz"), 2, 1)
    check(data)
    assert data["terminations"].tolist() == [0, 0, 0, 0, 1]


def test_imitation_transitions_without_rewards_are_refused_for_the_missing_returns(tmp_path):
    obs, next_obs, actions, _ = two_episodes()
    np.savez(tmp_path / "no_rews.npz", obs=obs, acts=actions, next_obs=next_obs, dones=np.eye(5)[4].astype(bool))
    with pytest.raises(InputError, match="no episode returns: give episode_returns, or per-step rewards"):
        load_experts(str(tmp_path / "no_rews.npz"), 2, 1)


def test_d4rl_keys_without_next_observations(tmp_path):
    obs, _, actions, rewards = two_episodes()
    np.savez(tmp_path / "d4rl.npz", observations=obs, actions=actions, rewards=rewards, terminals=np.array([0, 0, 0, 0, 1]),
             timeouts=np.array([0, 0, 1, 0, 0]))
    data = load_experts(str(tmp_path / "d4rl.npz"), 2, 1)
    check(data, next_obs_known=False)
    assert data["terminations"].tolist() == [0, 0, 0, 0, 1]


def test_a_d4rl_hdf5_file(tmp_path):
    h5py = pytest.importorskip("h5py")
    obs, next_obs, actions, rewards = two_episodes()
    with h5py.File(tmp_path / "d4rl.hdf5", "w") as file:
        for key, value in dict(observations=obs, actions=actions, next_observations=next_obs, rewards=rewards,
                               terminals=np.array([0, 0, 0, 0, 1]), timeouts=np.array([0, 0, 1, 0, 0])).items():
            file.create_dataset(key, data=value)
        file.create_group("infos").create_dataset("qpos", data=np.zeros((5, 3)))  # what D4RL also stores: ignored
    check(load_experts(str(tmp_path / "d4rl.hdf5"), 2, 1))


def test_unknown_keys_are_named_with_the_conventions_read(tmp_path):
    np.savez(tmp_path / "odd.npz", states=np.zeros((5, 2)), controls=np.zeros((5, 1)))
    with pytest.raises(InputError, match=r"no observations and actions under any known names; its keys are controls, states, and the conventions read are .*D4RL's"):
        load_experts(str(tmp_path / "odd.npz"), 2, 1)
