"""A flight controller's standard state through MAVSDK 4.x (the in-process
binding): what `groundstation status` prints."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncGenerator
from typing import Any


def _name(value: Any) -> str:
    """An enum member's name (MAVSDK 4's enums print as numbers)."""
    return str(getattr(value, "name", value))


async def first(gen: AsyncGenerator[Any, None], timeout_s: float) -> Any:
    """The first item a MAVSDK subscription yields (TimeoutError after timeout_s)."""
    try:
        return await asyncio.wait_for(gen.__anext__(), timeout_s)
    finally:
        await gen.aclose()


async def read_fc_status(url: str, timeout_s: float) -> dict[str, str]:
    """Connect at url, discover the autopilot and read its state once."""
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as m:
        await m.add_any_connection(url)
        system = await m.first_autopilot(timeout_s=timeout_s)
        if system is None:
            raise TimeoutError(f"no autopilot at {url} within {timeout_s:g} s")
        tel = TelemetryAsync(system)
        pos = await first(tel.subscribe_position(), timeout_s)
        att = await first(tel.subscribe_attitude_euler(), timeout_s)
        armed = await first(tel.subscribe_armed(), timeout_s)
        mode = await first(tel.subscribe_flight_mode(), timeout_s)
        landed = await first(tel.subscribe_landed_state(), timeout_s)
        health = await first(tel.subscribe_health(), timeout_s)
        return {
            "connection": url,
            "armed": str(armed),
            "flight_mode": _name(mode),
            "landed_state": _name(landed),
            "health": (
                f"gyro {health.is_gyrometer_calibration_ok}, "
                f"accel {health.is_accelerometer_calibration_ok}, "
                f"local position {health.is_local_position_ok}, "
                f"armable {health.is_armable}"
            ),
            "position": (
                f"lat {pos.latitude_deg:.7f} lon {pos.longitude_deg:.7f} "
                f"rel alt {pos.relative_altitude_m:.3f} m"
            ),
            "attitude": (
                f"roll {att.roll_deg:.2f} pitch {att.pitch_deg:.2f} yaw {att.yaw_deg:.2f} deg"
            ),
        }
