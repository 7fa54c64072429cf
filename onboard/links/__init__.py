"""Links: what the vehicle's code exchanges bytes and frames through."""

from onboard.links.transport import ByteLink

__all__ = ["ByteLink"]
