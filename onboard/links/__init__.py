"""Links: what the vehicle's code exchanges bytes and frames through."""

from onboard.links.transport import Link, LinkError, LinkStats

__all__ = ["Link", "LinkError", "LinkStats"]
