"""Errors that the CLI turns into one readable line and a non-zero exit."""


class TwistFmiError(Exception):
    """A user-facing error: its message names the parameter and the broken condition."""
