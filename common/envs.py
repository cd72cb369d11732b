"""Making an environment with a one-line error for a bad id, and the seed streams (docs/algorithm.md §8)."""

from __future__ import annotations

import os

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


def with_absorbing_indicator(env):
    """The absorbing-state indicator (docs/algorithm.md §4) as one more observation input, 0 in every real state."""
    import gymnasium as gym

    space = env.observation_space
    low, high = np.append(space.low, 0).astype(space.dtype), np.append(space.high, 1).astype(space.dtype)
    space = gym.spaces.Box(low, high, dtype=space.dtype)
    return gym.wrappers.TransformObservation(env, lambda obs: np.append(obs, 0).astype(space.dtype), space)


EXTRAS_INSTALL = "pip install -r requirements-extras.txt -c constraints.txt"


def check_video(env_id: str, capture_video: bool) -> bool:
    """--capture-video: moviepy and a renderer that works here, headless included (MUJOCO_GL=egl unless
    set), or one line saying what is missing."""
    if not capture_video:
        return False
    os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        import moviepy  # noqa: F401 (gymnasium's RecordVideo writes with it)
    except ImportError:
        raise InputError(f"--capture-video: writing videos needs the optional moviepy package: {EXTRAS_INSTALL}") from None
    import gymnasium as gym

    try:
        env = gym.make(env_id, render_mode="rgb_array")
        env.reset(seed=0)
        frame = env.render()
        env.close()
    except gym.error.Error:  # not the renderer: the env id itself
        make_checked_env(env_id).close()
        raise
    except Exception as error:  # a GL backend that cannot start fails at the env's import or its first frame
        raise InputError(f"--capture-video: no working renderer for {env_id} (MUJOCO_GL={os.environ['MUJOCO_GL']}: {type(error).__name__}: "
                         f"{error}); install EGL (libegl1) or OSMesa (libosmesa6) and set MUJOCO_GL to egl or osmesa") from None  # fmt: skip
    if frame is None or getattr(frame, "size", 0) == 0:
        raise InputError(f"--capture-video: {env_id} renders no frame")
    return True
