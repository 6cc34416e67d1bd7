"""The user-facing error type (standard library only: the command line imports it before
anything heavy)."""


class ConfigError(ValueError):
    """A user-facing configuration mistake; the message names the key."""
