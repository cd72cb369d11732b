"""Tiny envs: one with known terminations and truncations, for the absorbing-state tests, and one to learn.

`gym.make("tests.toy_env:ToyEnding-v0")` imports this module, which registers the id. Odd-numbered
episodes terminate at their 3rd step; even-numbered ones run into the 4-step time limit (a truncation).
The observation is (step, episode number), so every stored transition says where it came from."""

import gymnasium as gym
import numpy as np


class ToyEnding(gym.Env):
    observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def __init__(self):
        self.episode, self.t = 0, 0

    def _obs(self):
        return np.array([self.t, self.episode], dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.episode, self.t = self.episode + 1, 0
        return self._obs(), {}

    def step(self, action):
        self.t += 1
        terminated = self.episode % 2 == 1 and self.t == 3
        return self._obs(), float(np.sum(action)), terminated, False, {}


gym.register("ToyEnding-v0", entry_point=ToyEnding, max_episode_steps=4)


class ToyTarget(gym.Env):
    """A one-step lesson for a learning test: the observation is a target x ~ U(-1, 1), drawn anew each step, and
    the reward is 1 - |a - x|. The expert acts a = x (return 20 over the 20-step time limit)."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def _draw(self):
        self.target = self.np_random.uniform(-1.0, 1.0, 1).astype(np.float32)
        return self.target

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self._draw(), {}

    def step(self, action):
        reward = 1.0 - float(np.abs(np.asarray(action, np.float32) - self.target).sum())
        return self._draw(), reward, False, False, {}


gym.register("ToyTarget-v0", entry_point=ToyTarget, max_episode_steps=20)
