"""Exceptions with messages meant for users."""


class BsrtrackError(Exception):
    """Base class: the CLI prints the message on one line and exits 2."""


class ConfigError(BsrtrackError, ValueError):
    """A parameter, scenario file or override is invalid.

    The message names the offending field and what would be valid.
    """
