"""Errors that carry a user-facing message (CLI exit code 2, API 4xx)."""

from pathlib import Path


class InputError(ValueError):
    """Bad input from a user: a file, a parameter set, an option.

    The message must say what is wrong and where (file, key, line), in one line.
    """


def output_path(path) -> Path:
    """``path`` as a :class:`~pathlib.Path`; :class:`InputError` when its folder does not
    exist (an output is never written into a folder made up on the spot)."""
    path = Path(path)
    if not path.parent.is_dir():
        raise InputError(f"output {path}: folder {path.parent} does not exist (make it first)")
    return path
