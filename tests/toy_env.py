"""A tiny env with known terminations and truncations, for the absorbing-state tests.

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
