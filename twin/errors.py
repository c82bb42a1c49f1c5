"""Errors that carry a user-facing message (CLI exit code 2, API 4xx)."""


class InputError(ValueError):
    """Bad input from a user: a file, a parameter set, an option.

    The message must say what is wrong and where (file, key, line), in one line.
    """
