"""Making an environment with a one-line error for a bad id, and the seed streams (docs/algorithm.md §8)."""

from __future__ import annotations

import numpy as np

from common.files import InputError

SEED_STREAMS = ("reseed", "test", "controller", "rollout", "validation")  # [choice] one SeedSequence child per use of randomness


def derived_seeds(seed: int, stream: str, count: int) -> list[int]:
    """The first `count` seeds of one stream of `SeedSequence(seed)`: the env reseeds, the test episodes,
    the controller's scoring noise, the expert rollouts, or the validation test episodes that choose defaults. Runs with different seeds share none of them,
    and a stream's first n seeds are the same whatever the count, so a 20-episode test is the 100's
    first 20. (A child's seeds do not depend on how many siblings are spawned.)"""
    child = np.random.SeedSequence(seed).spawn(len(SEED_STREAMS))[SEED_STREAMS.index(stream)]
    return [int(value) for value in child.generate_state(count)]


def make_checked_env(env_id: str, **kwargs):
    """gym.make, with an unknown id or a space that is not a 1-D Box turned into an InputError."""
    import gymnasium as gym

    try:
        env = gym.make(env_id, **kwargs)
    except Exception as error:  # gym.error.Error, or the import of an `module:Env-v0` id failing
        raise InputError(f"--env-id: unknown environment {env_id!r} ({type(error).__name__}: {error})") from None
    spaces = (env.observation_space, env.action_space)
    if not all(isinstance(space, gym.spaces.Box) and len(space.shape) == 1 for space in spaces):
        env.close()
        raise InputError(f"--env-id: {env_id!r} needs 1-D Box observation and action spaces")
    return env
