"""The one exception the command line turns into exit code 2 (bad input)."""


class InputError(ValueError):
    """Bad input from a user: the message names the value and what is allowed."""
