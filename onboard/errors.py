"""Errors of the onboard package."""


class ConfigError(ValueError):
    """A configuration file is invalid: the message names the file, the field and the range."""
