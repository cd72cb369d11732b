"""ppo_gail.py: its outputs on every env, the autoreset boundary, GAE by hand, exact resume and bad input."""

import json
import math
import os
import signal

import numpy as np
import pytest
import torch
from conftest import ROOT, assert_input_error, csv_rows, only_run, run_checks_only, run_script
from test_reliability import interrupt_when

import evaluate
import ppo_gail

ENVS = ["Hopper-v5", "HalfCheetah-v5", "Walker2d-v5", "LunarLanderContinuous-v3"]
SHORT = ("--total-timesteps", 1024, "--num-steps", 256, "--num-envs", 1, "--num-minibatches", 4, "--update-epochs", 2,
         "--eval-every", 512, "--eval-every-episodes", 1, "--eval-episodes", 2, "--torch-threads", 1)  # fmt: skip


def scalars(run_dir):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run_dir))
    events.Reload()
    return {tag: [event.value for event in events.Scalars(tag)] for tag in events.Tags()["scalars"]}


@pytest.mark.parametrize("env_id", ENVS)
def test_a_short_run_writes_every_output(tiny_experts, env_id):
    folder = tiny_experts(env_id)
    run_script(folder, "ppo_gail.py", "--env-id", env_id, *SHORT, "--exp-name", "ppo_short")
    run_dir = only_run(folder, "ppo_short")
    config = json.loads((run_dir / "config.json").read_text())
    assert config["env_id"] == env_id and config["exp_name"] == "ppo_short" and config["num_envs"] == 1

    episodes = csv_rows(run_dir / "episodes.csv")
    assert episodes[0] == ["episode", "global_step", "return", "length", "exploration_weight"]
    steps = [int(row[1]) for row in episodes[1:]]
    assert [int(row[0]) for row in episodes[1:]] == list(range(1, len(episodes)))
    assert steps == sorted(steps) and all(0 < step <= 1024 for step in steps)
    assert all(math.isfinite(float(row[2])) and int(row[3]) >= 1 and float(row[4]) == 0.0 for row in episodes[1:])
    assert [int(row[0]) for row in csv_rows(run_dir / "evals.csv")[1:]] == [512, 1024]

    report = json.loads((run_dir / "eval.json").read_text())
    assert report["episodes"] == 2 and 0 <= report["expert_surpassing_rate"] <= 100 and report["train_time_s"] > 0
    assert all(math.isfinite(r) for r in report["returns"]) and "expert_policy" in report
    checkpoint = torch.load(run_dir / "checkpoint.pt", weights_only=False)
    assert checkpoint["global_step"] == 1024 and checkpoint["iteration"] == 4
    model = torch.load(run_dir / "model.pt", weights_only=True)
    assert model["activation"] == "tanh" and model["action_output"] == "clip"
    assert all(torch.isfinite(v).all() for part in ("actor", "critic", "discriminator") for v in model[part].values())

    found = scalars(run_dir)
    for tag in ("charts/episodic_return", "charts/SPS", "losses/policy_loss", "losses/value_loss", "losses/entropy",
                "losses/approx_kl", "losses/disc_loss", "disc/expert_accuracy", "disc/policy_accuracy", "rewards/imitation",
                "final/mean_return", "final/expert_surpassing_rate"):  # fmt: skip
        assert tag in found and all(math.isfinite(v) for v in found[tag]), tag
    assert all(0 <= v <= 1 for v in found["disc/expert_accuracy"] + found["disc/policy_accuracy"])
    assert found["charts/episodic_return"] == pytest.approx([float(row[2]) for row in episodes[1:]])

    # the shared evaluator rebuilds the same deterministic policy from model.pt alone
    result = run_script(ROOT, "evaluate.py", "--checkpoint", run_dir / "model.pt", "--experts", folder / "experts" / f"{env_id}.npz",
                        "--episodes", 2, "--out", folder / "recheck_ppo")  # fmt: skip
    assert json.loads((folder / "recheck_ppo" / "eval.json").read_text())["returns"] == report["returns"], result.stdout
    # and the report reads its runs, with the training wall time
    run_script(ROOT, "evaluate.py", "report", "--runs", run_dir, "--out", folder / "report_ppo")
    (row,) = [line for line in (folder / "report_ppo" / "summary.md").read_text().splitlines() if "| ppo_short |" in line]
    assert row.endswith(f"| {report['train_time_s']:.0f} ± 0 |"), row


# the autoreset boundary, on the toy env whose observation is (step, episode number)


def toy_experts(path):
    obs = np.array([[0.0, 1.0], [1.0, 1.0], [2.0, 1.0]], dtype=np.float32)
    np.savez(path, observations=obs, actions=np.zeros((3, 1), np.float32), next_observations=obs + [1.0, 0.0],
             terminations=np.array([0, 0, 1]), episode_returns=np.array([1.0]), episode_lengths=np.array([3]), episode_starts=np.array([0]))  # fmt: skip


@pytest.fixture
def in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    yield tmp_path
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def test_no_transition_crosses_an_episode_boundary_and_a_truncation_bootstraps(in_tmp, monkeypatch):
    toy_experts(in_tmp / "toy.npz")
    num_steps, num_envs = 12, 2
    rollouts, gae_inputs = [], []
    real_normalize, real_gae = ppo_gail.Discriminator.normalize, ppo_gail.advantages_and_returns

    def normalize(self, obs, action):
        if obs.shape[0] == num_steps * num_envs:  # the rollout's pairs, as D and R^I see them
            rollouts.append(obs.cpu().numpy().reshape(num_steps, num_envs, 2).copy())  # the buffer is reused
        return real_normalize(self, obs, action)

    def gae(rewards, values, next_values, terminations, dones, gamma, gae_lambda):
        gae_inputs.append([x.cpu().numpy().copy() for x in (values, next_values, terminations, dones)])
        return real_gae(rewards, values, next_values, terminations, dones, gamma, gae_lambda)

    monkeypatch.setattr(ppo_gail.Discriminator, "normalize", normalize)
    monkeypatch.setattr(ppo_gail, "advantages_and_returns", gae)
    ppo_gail.main(ppo_gail.Args(env_id="tests.toy_env:ToyEnding-v0", expert_path=str(in_tmp / "toy.npz"), total_timesteps=72,
                                num_steps=num_steps, num_envs=num_envs, num_minibatches=2, update_epochs=1, disc_batch_size=8,
                                eval_every=0, eval_episodes=0, torch_threads=1))  # fmt: skip
    assert len(rollouts) == len(gae_inputs) == 3
    for obs, (values, next_values, terminations, dones) in zip(rollouts, gae_inputs):
        step, episode = obs[..., 0], obs[..., 1]
        # every (s, a) is one the env acted on: odd episodes end by termination after step 2, even ones by the
        # 4-step time limit after step 3, so no pair holds an episode's final observation
        assert np.all(((episode % 2 == 1) & (step <= 2)) | ((episode % 2 == 0) & (step <= 3)))
        assert np.array_equal(terminations, (episode % 2 == 1) & (step == 2))
        assert np.array_equal(dones, ((episode % 2 == 1) & (step == 2)) | ((episode % 2 == 0) & (step == 3)))
        # within a rollout, each env's next observation continues its episode, or starts the next one after a done
        for t in range(num_steps - 1):
            continued = (step[t + 1] == step[t] + 1) & (episode[t + 1] == episode[t])
            restarted = (step[t + 1] == 0) & (episode[t + 1] == episode[t] + 1)
            assert np.all(np.where(dones[t] == 1, restarted, continued))
        # a truncation bootstraps from V(final s), not from the next episode's first state; a termination does not
        truncations = (dones == 1) & (terminations == 0)
        assert truncations.any() and np.all(next_values[truncations] != 0)
        later = truncations[:-1]
        assert np.all(next_values[:-1][later] != values[1:][later])


def test_gae_by_hand():
    rewards, values = torch.tensor([[1.0], [1.0], [1.0]]), torch.tensor([[0.5], [0.5], [0.5]])
    next_values = torch.tensor([[0.5], [2.0], [0.7]])  # step 1 ends its episode; 2.0 is V of its final state
    zeros = torch.zeros(3, 1)
    dones = torch.tensor([[0.0], [1.0], [0.0]])
    advantages, returns = ppo_gail.advantages_and_returns(rewards, values, next_values, zeros, dones, 0.9, 0.8)
    # truncated: delta_1 = 1 + 0.9 * 2.0 - 0.5 = 2.3, nothing from step 2 flows back; delta_0 = 0.95
    assert advantages.squeeze(1).tolist() == pytest.approx([0.95 + 0.72 * 2.3, 2.3, 1 + 0.9 * 0.7 - 0.5])
    assert torch.allclose(returns, advantages + values)
    advantages, _ = ppo_gail.advantages_and_returns(rewards, values, next_values, dones, dones, 0.9, 0.8)
    assert advantages[1].item() == pytest.approx(0.5)  # terminated: no bootstrap


def test_reward_scaling_matches_gymnasiums_normalize_reward_through_terminations_and_truncations():
    """The same rewards through Gymnasium's NormalizeReward (clipped to +-10 as in CleanRL) and through
    scale_rewards: a truncation must not restart the discounted return, a termination must."""
    import gymnasium as gym

    rewards = np.array([1.0, 2.0, -1.0, 3.0, 0.5, 4.0, 2.0, -2.0])
    terminated = np.array([0, 0, 1, 0, 0, 0, 1, 0], dtype=bool)
    truncated = np.array([0, 0, 0, 0, 1, 0, 0, 0], dtype=bool)

    class Scripted(gym.Env):
        observation_space, action_space = gym.spaces.Box(-1, 1, (1,)), gym.spaces.Box(-1, 1, (1,))
        t = 0

        def reset(self, seed=None, options=None):
            return np.zeros(1, dtype=np.float32), {}

        def step(self, action):
            t, self.t = self.t, self.t + 1
            return np.zeros(1, dtype=np.float32), float(rewards[t]), bool(terminated[t]), bool(truncated[t]), {}

    env = gym.wrappers.NormalizeReward(Scripted(), gamma=0.9)
    expected = []
    for t in range(len(rewards)):
        expected.append(np.clip(env.step(np.zeros(1))[1], -10, 10))
        if terminated[t] or truncated[t]:
            env.reset()
    scaled = ppo_gail.scale_rewards(rewards[:, None], terminated[:, None], np.zeros(1), ppo_gail.RunningMeanStd((1,)), 0.9)
    np.testing.assert_allclose(scaled[:, 0], expected, rtol=1e-3)  # the running statistics' prior count, 1e-4, against 0


class FakeEnvs:
    """A vector env that records the seeds it is reset with."""

    def __init__(self, num_envs):
        self.num_envs = num_envs
        self.envs = [type("E", (), {"unwrapped": type("U", (), {"np_random": np.random.default_rng(0)})()})() for _ in range(num_envs)]

    def reset(self, seed, options):
        self.seeds = seed
        return np.zeros((self.num_envs, 1)), {}


def test_first_seeds_of_several_envs_come_from_the_reseed_stream():
    """Env 0 starts from the run's seed, the others from the reseed stream: seeds 1 and 2 share no start."""
    starts = {}
    for seed in (1, 2):
        envs = FakeEnvs(3)
        state = {"starts": [None] * 3, "actions": [[], [], []], "episode_returns": [0.0] * 3, "episode_lengths": [0] * 3, "reseeds": 0}
        ppo_gail.start_episodes(envs, np.array([True, True, True]), state, ppo_gail.Args(seed=seed))
        assert envs.seeds == [seed, *ppo_gail.derived_seeds(seed, "reseed", 2)] and state["reseeds"] == 2
        starts[seed] = set(envs.seeds)
    assert not starts[1] & starts[2]


def test_running_normalisation_centres_the_reward():
    rms = ppo_gail.RunningMeanStd((1,))
    rewards = np.array([[1.0, 2.0], [3.0, 4.0]])
    centred = ppo_gail.center_rewards(rewards, rms)
    assert rms.mean[0] == pytest.approx(2.5, rel=1e-4) and centred.mean() == pytest.approx(0.0, abs=1e-3)
    assert centred.std() == pytest.approx(1.0, rel=1e-3) and np.all(np.diff(centred.reshape(-1)) > 0)


def test_the_evaluator_rebuilds_a_clipped_gaussian_actor_with_its_observation_statistics():
    actor = ppo_gail.Actor(3, 2, 8, np.array([-1.0, -2.0]), np.array([1.0, 2.0]))
    with torch.no_grad():
        actor.mean.weight.mul_(1000)  # means far outside the bounds, so that the clip acts
        actor.obs_mean.copy_(torch.tensor([1.0, -1.0, 0.5]))
        actor.obs_std.copy_(torch.tensor([2.0, 0.5, 1.0]))
    policy = evaluate.deterministic_policy(actor.state_dict(), activation="tanh", action_output="clip")
    for obs in np.random.default_rng(0).normal(0, 3, (20, 3)).astype(np.float32):
        expected = actor.deterministic(torch.as_tensor(obs)).detach().numpy()
        assert np.allclose(policy(obs), expected, atol=1e-6)
        assert np.all(np.abs(expected) <= [1.0, 2.0])
    with pytest.raises(ValueError):
        evaluate.deterministic_policy(actor.state_dict(), activation="sigmoid")


def test_sigint_then_resume_matches_an_uninterrupted_run(tiny_experts):
    folder = tiny_experts("LunarLanderContinuous-v3")
    flags = ("--env-id", "LunarLanderContinuous-v3", "--total-timesteps", 4096, "--num-steps", 256, "--num-envs", 2, "--num-minibatches", 4,
             "--update-epochs", 2, "--eval-every", 1024, "--eval-every-episodes", 1, "--eval-episodes", 0, "--torch-threads", 1)  # fmt: skip
    run_script(folder, "ppo_gail.py", *flags, "--exp-name", "ppo_straight")
    straight = only_run(folder, "ppo_straight")

    def ready(process):
        files = list((folder / "runs").glob("*__ppo_cut__*/episodes.csv"))
        return bool(files) and len(csv_rows(files[0])) > 1 and int(csv_rows(files[0])[-1][1]) > 1100

    code, _, stderr = interrupt_when([os.path.join(ROOT, "ppo_gail.py"), *map(str, flags), "--exp-name", "ppo_cut"], folder, ready)
    cut = only_run(folder, "ppo_cut")
    assert code == 130 and f"--resume {os.path.join('runs', cut.name)}" in stderr
    stopped_at = torch.load(cut / "checkpoint.pt", weights_only=False)["global_step"]
    assert 1024 <= stopped_at < 4096 and stopped_at % 512 == 0 and not (cut / "model.pt").exists()

    run_script(folder, "ppo_gail.py", "--resume", cut)
    assert csv_rows(cut / "episodes.csv") == csv_rows(straight / "episodes.csv")  # the episodes in flight were replayed
    assert csv_rows(cut / "evals.csv") == csv_rows(straight / "evals.csv")
    final_cut, final_straight = (torch.load(d / "checkpoint.pt", weights_only=False) for d in (cut, straight))
    assert final_cut["global_step"] == final_straight["global_step"] == 4096
    for key in ("actor", "critic", "discriminator"):
        for name, value in final_straight[key].items():
            assert torch.equal(value, final_cut[key][name]), (key, name)


def test_two_envs_ending_together_reseed_as_their_episodes_are_counted(monkeypatch):
    """Episodes 9 and 10 end on the same step: only the env whose episode was the 10th reseeds."""
    envs, state = FakeEnvs(2), {"starts": [{}, {}], "actions": [[], []], "episode_returns": [0.0, 0.0], "episode_lengths": [0, 0], "reseeds": 0}
    args = ppo_gail.Args(seed=1, reseed_every=10)
    ppo_gail.start_episodes(envs, np.array([True, True]), state, args, np.zeros((2, 1)), reseed=np.array([False, True]))
    assert envs.seeds[0] is None and envs.seeds[1] == ppo_gail.derived_seeds(1, "reseed", 1)[0] and state["reseeds"] == 1


def test_total_episodes_stops_after_n_episodes(tiny_experts):
    folder = tiny_experts("Hopper-v5")
    run_script(folder, "ppo_gail.py", "--env-id", "Hopper-v5", "--total-episodes", 5, "--num-steps", 64, "--num-minibatches", 2,
               "--update-epochs", 1, "--eval-every", 0, "--eval-episodes", 1, "--torch-threads", 1, "--exp-name", "ppo_episodes")  # fmt: skip
    run_dir = only_run(folder, "ppo_episodes")
    assert len(csv_rows(run_dir / "episodes.csv")) == 6 and (run_dir / "eval.json").exists()


@pytest.mark.parametrize("flags, words", [
    (("--num-minibatches", 0), ("--num-minibatches",)),
    (("--num-envs", 0), ("--num-envs",)),
    (("--num-steps", 65, "--num-minibatches", 2), ("--num-minibatches", "divide")),
    (("--learning-rate", "nan"), ("--learning-rate",)),
    (("--gae-lambda", 2), ("--gae-lambda",)),
    (("--env-id", "NoSuchEnv-v0"), ("--env-id", "NoSuchEnv-v0")),
    (("--expert-path", "missing.npz"), ("missing.npz",)),
])  # fmt: skip
def test_bad_input_is_one_line(tmp_path, flags, words):
    assert_input_error(run_checks_only(tmp_path, "ppo_gail.py", "--total-timesteps", 64, *flags), *words)
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").iterdir())


def test_resume_keeps_the_runs_settings_and_refuses_another_scripts_run(tiny_experts):
    folder = tiny_experts("Hopper-v5")
    run_script(folder, "ppo_gail.py", "--env-id", "Hopper-v5", "--total-timesteps", 128, "--num-steps", 64, "--num-minibatches", 2,
               "--update-epochs", 1, "--eval-every", 0, "--eval-episodes", 0, "--torch-threads", 1, "--exp-name", "ppo_resume")  # fmt: skip
    run_dir = only_run(folder, "ppo_resume")
    assert_input_error(run_script(folder, "ppo_gail.py", "--resume", run_dir, "--clip-coef", 0.3, check=False), "--clip-coef")
    run_script(folder, "td3_sac_gail_fixed.py", "--env-id", "Hopper-v5", "--total-timesteps", 150, "--learning-starts", 100, "--batch-size", 32,
               "--eval-every", 0, "--eval-episodes", 0, "--torch-threads", 1, "--exp-name", "td3_for_ppo")  # fmt: skip
    assert_input_error(run_script(folder, "ppo_gail.py", "--resume", only_run(folder, "td3_for_ppo"), check=False), "--resume", "format")
