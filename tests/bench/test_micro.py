"""make bench's per-call benchmarks time what they name."""

from __future__ import annotations

from bench.__main__ import _radio_frames


def test_the_radio_parse_benchmarks_time_an_accepted_frame_each_call() -> None:
    """The same signed frame parsed again must be taken, not refused as a replay: else
    the benchmark would time a refusal."""
    rows = _radio_frames()
    parses = [fn for name, fn in rows.items() if "_parse_" in name]
    assert len(parses) >= 1 and any(name.endswith("_pymavlink") for name in rows)
    for parse in parses:
        for _ in range(3):
            got = parse()
            assert isinstance(got, list) and len(got) == 1
            assert got[0].get_type() == "AEROCARRY_TRAJECTORY"
