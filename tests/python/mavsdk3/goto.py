"""goto: arm, take off, then goto_location 15 m south of home and 20 m above it (the example's
point, whose 190 m west is across the chain's heading)."""

import asyncio

from common import connect, main


async def run():
    drone = await connect()
    print("-- Arming")
    await drone.action.arm()
    print("-- Taking off")
    await drone.action.takeoff()
    await asyncio.sleep(1)
    async for terrain in drone.telemetry.home():
        absolute_altitude = terrain.absolute_altitude_m
        break
    flying_alt = absolute_altitude + 20.0
    await drone.action.goto_location(47.397606, 8.543060, flying_alt, 0)
    print("-- Flying there")


main(run)
