"""What a program's runner sets up, for the vehicle daemon and the groundstation's
flight runner alike: its links opened by URI (and closed together), the radio's
signing key and persisted state, and the real-time loop on an injected clock."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from onboard.links.transport import Link
from onboard.links.uri import open_link
from onboard.protocol.signing import Signing, read_key, timestamp_from_unix_ns
from onboard.runtime import Clock, LoopStats, RealtimeLoop

__all__ = ["Runner"]


class Runner:
    """Links, signing and the loop of one program."""

    def __init__(self, clock: Clock, period_ns: int, spin_ns: int = 0) -> None:
        self.clock = clock
        self.links: list[Link] = []
        self.signing: Signing | None = None
        self.loop = RealtimeLoop(clock, period_ns, spin_ns)

    def open(self, uri: str, where: str) -> Link:
        """A link by URI (ConfigError: malformed; LinkError: does not open), closed with
        the others by close()."""
        link = open_link(uri, where)
        self.links.append(link)
        return link

    def sign(
        self,
        key_path: Path | None,
        link_id: int,
        state_path: Path | None,
        unix_now_ns: int,
        known_link_ids: frozenset[int] | None = None,
    ) -> Signing | None:
        """MAVLink 2 signing with the fleet key (None: no key, unsigned); the send
        timestamp starts from the UTC time given (only that seeds signing's clock);
        frames signed from a link id not in known_link_ids are refused (None: any)."""
        if key_path is not None:
            self.signing = Signing(
                read_key(key_path),
                link_id=link_id,
                state_path=state_path,
                initial_timestamp=timestamp_from_unix_ns(unix_now_ns),
                known_link_ids=known_link_ids,
            )
        return self.signing

    def run(self, step: Callable[[int], None], stop: Callable[[], bool]) -> LoopStats:
        """The loop until stop(); the signing state is saved however it ends."""
        try:
            return self.loop.run(step, stop)
        finally:
            if self.signing is not None:
                self.signing.save()

    def close(self) -> None:
        for link in self.links:
            link.close()
