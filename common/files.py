"""Errors that name the bad input, and file writes that leave the previous file intact."""

from __future__ import annotations

import json
import os
import sys
from typing import Callable


class InputError(Exception):
    """A user-supplied flag or file is unusable. The message names it."""


def fail(message: str) -> None:
    """The one-line error every script ends with on bad input: `error: ...` on stderr, exit 2."""
    print(f"error: {message}", file=sys.stderr)
    sys.exit(2)


def atomic_write(path: str, write: Callable[[str], None], what: str = "file") -> None:
    """`write(tmp_path)`, then rename onto `path`: a crash or a full disk mid-write leaves the previous
    file intact. The one atomic save behind every checkpoint, model, dataset and json of the project."""
    tmp_path = f"{path}.tmp"
    try:
        write(tmp_path)
        os.replace(tmp_path, path)
    except BaseException as error:  # a full disk (torch.save raises RuntimeError for it), or a stop mid-write
        if os.path.lexists(tmp_path):
            os.remove(tmp_path)
        if not isinstance(error, (OSError, RuntimeError)):
            raise
        reason = error.strerror if isinstance(error, OSError) and error.strerror else error
        raise InputError(f"{path}: cannot write {what} ({reason}); the previous one is intact") from None


def save_torch(obj, path: str, what: str = "the checkpoint") -> None:
    import torch

    atomic_write(path, lambda tmp_path: torch.save(obj, tmp_path), what)


def write_json_atomic(path: str, payload: dict) -> None:
    def write(tmp_path):
        with open(tmp_path, "w") as file:
            json.dump(payload, file, indent=2)

    atomic_write(path, write, "the json")


def save_npz(path: str, arrays: dict, compressed: bool = False) -> None:
    import numpy as np

    def write(tmp_path):
        with open(tmp_path, "wb") as file:  # a file object: np.savez would add .npz to a name
            (np.savez_compressed if compressed else np.savez)(file, **arrays)

    atomic_write(path, write, "the arrays")


def read_json_object(path: str) -> dict:
    """A json file's top-level object, or {} where the file is missing, unreadable or not an object."""
    try:
        with open(path) as file:
            content = json.load(file)
    except (OSError, ValueError, UnicodeDecodeError, RecursionError):
        return {}
    return content if isinstance(content, dict) else {}
