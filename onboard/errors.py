"""Errors the onboard package shares (the groundstation uses them too)."""

__all__ = ["ConfigError", "LinkError"]


class ConfigError(ValueError):
    """A configuration file is invalid: the message names the file, the field and the range."""


class LinkError(RuntimeError):
    """A link that cannot be opened, has gone away or is closed (its URI in the message)."""
