"""The replay memory of every off-policy rung: preallocated numpy arrays, sampled through torch views of them.

A rung names what it stores by subclassing with its own KEYS, in the order `add` takes them:

    class ReplayBuffer(ReplayMemory):
        KEYS = ("obs", "actions", "next_obs", "rewards", "terminations")
"""

from __future__ import annotations

import numpy as np
import torch

from common.files import InputError


class ReplayMemory:
    """One float32 array per key of KEYS, `capacity` rows each: obs and next_obs with obs_dim columns, actions
    with act_dim, every other key a scalar per transition. Writing wraps around once the memory is full."""

    KEYS: tuple[str, ...] = ()

    def __init__(self, obs_dim: int, act_dim: int, capacity: int, device):
        self.capacity, self.size, self.pos, self.device = capacity, 0, 0, device
        widths = {"obs": obs_dim, "actions": act_dim, "next_obs": obs_dim}
        try:
            for key in self.KEYS:
                setattr(self, key, np.zeros((capacity, widths[key]) if key in widths else capacity, dtype=np.float32))
        except MemoryError:
            raise InputError(f"--buffer-size {capacity}: the replay buffer does not fit in memory") from None
        self.views = {key: torch.from_numpy(getattr(self, key)) for key in self.KEYS}

    def add(self, *transition):
        """One transition, its values in KEYS' order."""
        for key, value in zip(self.KEYS, transition, strict=True):
            getattr(self, key)[self.pos] = value
        self.pos = (self.pos + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int, keys: tuple[str, ...] = ()):
        """`batch_size` transitions drawn uniformly with torch's generator, as tensors on the device (all KEYS,
        or those given)."""
        idx = torch.randint(self.size, (batch_size,))
        if self.device.type == "cuda":  # through pinned memory, so that the copy does not block the CPU
            return [self.views[key][idx].pin_memory().to(self.device, non_blocking=True) for key in keys or self.KEYS]
        return [self.views[key][idx].to(self.device) for key in keys or self.KEYS]

    def state_dict(self):
        n = self.size  # the filled part only; pos tells where writing continues
        return {"size": n, "pos": self.pos,
                **{key: torch.from_numpy(getattr(self, key)[:n].copy()) for key in self.KEYS}}

    def load_state_dict(self, state):
        if state["size"] > self.capacity:
            raise InputError(f"checkpoint: its replay buffer holds {state['size']} transitions, "
                             f"more than --buffer-size {self.capacity}")
        self.size, self.pos = state["size"], state["pos"] % self.capacity
        for key in self.KEYS:
            getattr(self, key)[: self.size] = state[key].numpy()
