"""What every script here starts with, as MAVSDK-Python's examples do: a `System` on its own
mavsdk_server port, connected, with a global position and home. The URL and the port come from the
command line (`script.py URL PORT`), so the suite can run each against its own server."""

from __future__ import annotations

import asyncio
import sys

from mavsdk import System

# The systems made, so that their mavsdk_server is stopped however the script ends (left running,
# its output reader keeps the interpreter alive after an exception).
_made: list[System] = []


async def connect() -> System:
    url, port = sys.argv[1], int(sys.argv[2])
    drone = System(port=port)
    _made.append(drone)
    await drone.connect(system_address=url)
    print("Waiting for drone to connect...")
    async for state in drone.core.connection_state():
        if state.is_connected:
            print("-- Connected to drone!")
            break
    print("Waiting for drone to have a global position estimate...")
    async for health in drone.telemetry.health():
        if health.is_global_position_ok and health.is_home_position_ok:
            print("-- Global position estimate OK")
            break
    return drone


async def wait_landed(drone: System) -> None:
    """Returns once the drone has been in the air and is on the ground again (mission.py's
    `observe_is_in_air`)."""
    was_in_air = False
    async for in_air in drone.telemetry.in_air():
        was_in_air = was_in_air or in_air
        if was_in_air and not in_air:
            print("-- Landed")
            return


def main(run) -> None:
    try:
        asyncio.run(asyncio.wait_for(run(), timeout=float(sys.argv[3]) if len(sys.argv) > 3 else 120.0))
    finally:
        for drone in _made:
            drone._stop_mavsdk_server()
