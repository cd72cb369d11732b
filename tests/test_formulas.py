"""Each formula of docs/algorithm.md at tensor level, against an independent computation."""

import math
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
import torch
import torch.nn.functional as F
from torch.distributions import AffineTransform, Normal, TanhTransform, TransformedDistribution

import td3_sac as rl
from common.expert_data import defaults_from_experts
import td3_sac_gail_adaptive as adaptive
import td3_sac_gail_fixed as fixed
from td3_sac_gail_fixed import Actor, Discriminator, TwinCritic, exploration_reward, gradient_penalty_of, imitation_reward


class Spaces:
    def __init__(self, obs_dim, low, high):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
        self.action_space = gym.spaces.Box(np.array(low, np.float32), np.array(high, np.float32))


def test_the_actors_log_probability_is_the_tanh_affine_gaussians():
    torch.manual_seed(0)
    env = Spaces(5, [-2.0, 0.0], [2.0, 1.0])  # scale (2, 0.5), bias (0, 0.5)
    actor = Actor(env, 16)
    obs = torch.randn(64, 5)
    torch.manual_seed(1)
    actions, log_prob = actor(obs)
    # the same noise through torch.distributions: u ~ N(mean, std), a = tanh(u) * scale + bias
    hidden = actor.trunk(obs)
    mean = actor.mean(hidden)
    log_std = -5.0 + 0.5 * 7.0 * (torch.tanh(actor.log_std(hidden)) + 1)
    torch.manual_seed(1)
    pre_tanh = mean + log_std.exp() * torch.randn_like(mean)
    squashed = TransformedDistribution(Normal(mean, log_std.exp()), [TanhTransform(), AffineTransform(actor.action_bias, actor.action_scale)])
    expected = squashed.log_prob(torch.tanh(pre_tanh) * actor.action_scale + actor.action_bias).sum(-1)
    torch.testing.assert_close(actions, torch.tanh(pre_tanh) * actor.action_scale + actor.action_bias)
    # TanhTransform's inverse loses precision near |a| = 1, so compare where the samples are not saturated
    safe = (pre_tanh.abs() < 3).all(-1)
    assert safe.sum() > 40
    torch.testing.assert_close(log_prob[safe], expected[safe], rtol=1e-4, atol=1e-4)
    assert torch.all(actions >= torch.tensor([-2.0, 0.0])) and torch.all(actions <= torch.tensor([2.0, 1.0]))


def test_the_deterministic_action_is_tanh_of_the_mean():
    actor = Actor(Spaces(3, [-1.0], [3.0]), 8)
    obs = torch.randn(4, 3)
    expected = torch.tanh(actor.mean(actor.trunk(obs))) * 2.0 + 1.0
    torch.testing.assert_close(actor.deterministic(obs), expected)


def test_the_fused_twin_critic_is_two_plain_mlps():
    torch.manual_seed(0)
    env, hidden = Spaces(4, [-1.0, -1.0], [1.0, 1.0]), 8
    qf = TwinCritic(env, hidden)
    obs, action = torch.randn(10, 4), torch.rand(10, 2) * 2 - 1
    for j in range(2):
        plain = torch.nn.Sequential(torch.nn.Linear(6, hidden), torch.nn.ReLU(), torch.nn.Linear(hidden, hidden), torch.nn.ReLU(), torch.nn.Linear(hidden, 1))
        with torch.no_grad():  # critic j's slice of the fused first layer, and its ensemble member
            plain[0].weight.copy_(qf.input_layer.weight[j * hidden : (j + 1) * hidden])
            plain[0].bias.copy_(qf.input_layer.bias[j * hidden : (j + 1) * hidden])
            plain[2].weight.copy_(qf.hidden_layer.weight[j].T)
            plain[2].bias.copy_(qf.hidden_layer.bias[j, 0])
            plain[4].weight.copy_(qf.output_layer.weight[j].T)
            plain[4].bias.copy_(qf.output_layer.bias[j, 0])
        torch.testing.assert_close(qf(obs, action)[j], plain(torch.cat([obs, action], -1)).squeeze(-1))


def test_the_two_imitation_rewards():
    logits = torch.tensor([-20.0, -2.0, 0.0, 1.5, 20.0], dtype=torch.float64)
    d = torch.sigmoid(logits)
    torch.testing.assert_close(imitation_reward(logits, "gail")[1:4], -torch.log(1 - d)[1:4])  # -log(1 - D)
    torch.testing.assert_close(imitation_reward(logits, "airl")[1:4], (torch.log(d) - torch.log(1 - d))[1:4])  # log D - log(1 - D)
    assert torch.isfinite(imitation_reward(logits, "gail")).all() and float(imitation_reward(logits, "gail")[-1]) == pytest.approx(20.0)
    assert torch.all(imitation_reward(logits, "gail") > 0)  # the survival bonus that absorbing states correct for


def test_the_gradient_penalty_on_a_discriminator_whose_gradient_is_known():
    """D(x) = w . x has gradient w everywhere: GP = (||w|| - 1)^2 at every interpolate."""
    disc = Discriminator(torch.zeros(4, 3), torch.zeros(4, 1), hidden_dim=2)
    weights = torch.tensor([[3.0, 0.0, 4.0, 0.0]])  # ||w|| = 5
    linear = torch.nn.Linear(4, 1, bias=False)
    with torch.no_grad():
        linear.weight.copy_(weights)
    disc.net = linear
    expert, policy = torch.randn(16, 4), torch.randn(16, 4)
    assert float(gradient_penalty_of(disc, expert, policy).detach()) == pytest.approx(16.0)
    with torch.no_grad():
        linear.weight.copy_(weights / 5)  # a unit gradient: no penalty
    assert float(gradient_penalty_of(disc, expert, policy).detach()) == pytest.approx(0.0, abs=1e-10)


def test_the_discriminator_loss_is_the_sum_of_the_two_bce_means():
    torch.manual_seed(0)
    disc = Discriminator(torch.randn(8, 3), torch.randn(8, 1), hidden_dim=4)
    optimizer = torch.optim.SGD(disc.parameters(), lr=0.0)
    expert, policy = torch.randn(5, 4), torch.randn(5, 4)
    with torch.no_grad():
        logits = disc(torch.cat([expert, policy]))
    bce = F.binary_cross_entropy_with_logits
    expected = bce(logits[:5], torch.ones(5)) + bce(logits[5:], torch.zeros(5))
    loss = adaptive.update_discriminator(disc, optimizer, expert, policy, gp_weight=0.0)["losses/disc_loss"].detach()
    assert float(loss) == pytest.approx(float(expected), rel=1e-6)
    assert float(loss) == pytest.approx(2 * float(bce(logits, torch.cat([torch.ones(5), torch.zeros(5)]))), rel=1e-6)  # not one mean


def test_the_exploration_reward_is_standardised_entropy():
    log_prob = torch.tensor([-1.0, -3.0, 2.0, 0.5])
    entropy = -log_prob
    torch.testing.assert_close(exploration_reward(log_prob), (entropy - entropy.mean()) / (entropy.std() + 1e-8))
    torch.testing.assert_close(exploration_reward(log_prob / 3.0) * 1.0, exploration_reward(log_prob), rtol=1e-5, atol=1e-6)  # per-dim: same


class FakeBuffer:
    """A replay buffer whose transitions say their own position: obs[i] = (i, 0) with the indicator 0."""

    def __init__(self, size, capacity, pos):
        self.size, self.capacity, self.pos, self.device = size, capacity, pos, "cpu"
        obs = torch.zeros(capacity, 2)
        obs[:, 0] = torch.arange(capacity, dtype=torch.float32)
        self.views = {"obs": obs, "actions": torch.zeros(capacity, 1)}


def window(k):
    """The controller's flags for score_windows: K = k, airl's R^I (the logit itself), R^E unscaled."""
    return SimpleNamespace(adapt_window=k, reward_type="airl", exploration_scale="unit")


class PositionDiscriminator(torch.nn.Module):
    """D's logit is the transition's position, so R^I (airl) reads back which transitions were scored."""

    def normalize(self, obs, action):
        return obs

    def forward(self, inputs):
        return inputs[:, 0]


class ConstantActor(torch.nn.Module):
    def forward(self, obs):
        return torch.zeros(obs.shape[0], 1), torch.zeros(obs.shape[0])


@pytest.mark.parametrize("pos", [6, 2])  # the second wraps around the ring buffer's end
def test_score_windows_calls_the_last_k_written_the_newest(pos):
    rb = FakeBuffer(size=10, capacity=10, pos=pos)
    recent, previous = adaptive.score_windows(rb, PositionDiscriminator(), ConstantActor(), 0.0, window(3))
    written = [(pos - 6 + i) % 10 for i in range(6)]  # oldest first
    assert recent.tolist() == written[3:] and previous.tolist() == written[:3]


def test_score_windows_count_env_steps_not_absorbing_self_loops():
    """Each termination adds s_abs's self-loop (indicator 1) after its step: the windows skip those entries,
    so each holds K env steps and the two windows meet at the same step as without absorbing states."""
    rb = FakeBuffer(size=20, capacity=20, pos=20)
    loops = [5, 9, 15, 17]  # an entry after a terminal step
    rb.views["obs"][loops, 1] = 1.0
    recent, previous = adaptive.score_windows(rb, PositionDiscriminator(), ConstantActor(), 0.0, window(4))
    steps = [i for i in range(20) if i not in loops]
    assert recent.tolist() == steps[-4:] and previous.tolist() == steps[-8:-4]


def test_the_controller_scores_with_the_current_weight():
    rb = FakeBuffer(size=10, capacity=10, pos=6)
    recent, _ = adaptive.score_windows(rb, PositionDiscriminator(), ConstantActor(), 0.25, window(3))
    assert recent.tolist() == pytest.approx([0.75 * i for i in (3, 4, 5)])  # (1 - w) R^I + w R^E, R^E = 0 here
    assert not math.isnan(float(recent.sum()))


def test_task_defaults_come_from_how_the_expert_episodes_end():
    """Most episodes terminated (a lander's landings): airl without absorbing states; most run to the time limit
    (a hopper's 1000 steps): gail with them. The same rule for every env: no env id goes in. A flag given wins."""
    def ending(terminations, episodes):
        return {"terminations": np.array(terminations, dtype=bool), "episode_returns": np.zeros(episodes)}

    assert defaults_from_experts(ending([0, 0, 1, 0, 0, 1, 0, 1], 3)) == ("airl", False)
    assert defaults_from_experts(ending(np.zeros(3000), 3)) == ("gail", True)
    assert defaults_from_experts(ending([1, 0, 0, 0], 3)) == ("gail", True)  # 1 of 3 episodes
    assert defaults_from_experts(ending(np.zeros(3000), 3), "airl", False) == ("airl", False)
    assert defaults_from_experts(ending([1, 1], 2), None, True) == ("airl", True)


class KnownCritic(torch.nn.Module):
    """Q_1(s, a) = s_0 + a_0 and Q_2 = s_0 + 2 a_0: the twin critics' (2, B) values are known by hand."""

    def forward(self, obs, action):
        return torch.stack([obs[:, 0] + action[:, 0], obs[:, 0] + 2 * action[:, 0]])


def test_the_target_bootstraps_through_s_abs_with_its_one_action_and_no_entropy():
    # s' = (s'_0, indicator): a real state, then s_abs (indicator 1), then a real state after a termination
    next_obs = torch.tensor([[1.0, 0.0], [5.0, 1.0], [2.0, 0.0]])
    next_actions, next_log_prob = torch.tensor([[0.5], [0.9], [-1.0]]), torch.tensor([-2.0, -7.0, 3.0])
    rewards, terminations, absorbing_action = torch.tensor([1.0, 0.5, -1.0]), torch.tensor([0.0, 0.0, 1.0]), torch.tensor([0.25])
    target = fixed.critic_target(KnownCritic(), next_obs, next_actions, next_log_prob, rewards, terminations, alpha=0.1,
                                 gamma=0.9, absorbing_action=absorbing_action)
    real = 1.0 + 0.9 * (min(1.0 + 0.5, 1.0 + 1.0) - 0.1 * -2.0)  # y = r + gamma (min_j Q_j - alpha log pi)
    absorbing = 0.5 + 0.9 * min(5.0 + 0.25, 5.0 + 0.5)  # a_abs in place of a', no entropy term at s_abs
    terminal = -1.0  # a termination cuts the bootstrap
    torch.testing.assert_close(target, torch.tensor([real, absorbing, terminal]))


def test_the_rl_target_is_the_soft_td3_target():
    next_obs, next_actions = torch.tensor([[1.0], [3.0]]), torch.tensor([[0.5], [-1.0]])
    target = rl.critic_target(KnownCritic(), next_obs, next_actions, torch.tensor([-2.0, 1.0]), torch.tensor([1.0, 2.0]),
                              torch.tensor([0.0, 1.0]), alpha=0.1, gamma=0.9)
    torch.testing.assert_close(target, torch.tensor([1.0 + 0.9 * (1.5 + 0.2), 2.0]))


def test_the_critic_loss_sums_the_twin_critics_mean_squared_errors():
    q_values, target = torch.tensor([[1.0, 2.0, 3.0], [0.0, 0.0, 1.0]]), torch.tensor([1.0, 0.0, 2.0])
    expected = (0 + 4 + 1) / 3 + (1 + 0 + 1) / 3
    assert float(fixed.critic_loss(q_values, target)) == pytest.approx(expected)
    assert float(rl.critic_loss(q_values, target)) == pytest.approx(expected)


def test_the_actor_loss_leaves_s_abs_out():
    values, real = torch.tensor([2.0, -4.0, 100.0]), torch.tensor([1.0, 1.0, 0.0])  # the last row is s_abs
    assert float(fixed.masked_mean(values, real)) == pytest.approx(-1.0)
    assert float(fixed.masked_mean(values, torch.zeros(3))) == 0.0  # a batch of s_abs alone: no actor signal
