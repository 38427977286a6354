"""Exceptions with messages meant for users."""


class BsrtrackError(Exception):
    """Base class: the CLI prints the message on one line and exits 2."""


class ConfigError(BsrtrackError, ValueError):
    """A parameter, scenario file or override is invalid.

    The message names the offending field and what would be valid.
    """


class InputError(BsrtrackError, ValueError):
    """A value given to a public function (a pose, a state, a demand) is unusable.

    Raised before anything is computed or any state is changed, so a caller
    (a hardware loop, for one) can skip the sample and carry on.
    """
