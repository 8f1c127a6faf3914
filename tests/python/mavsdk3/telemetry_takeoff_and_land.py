"""telemetry_takeoff_and_land: the same, printing the altitude and the in-air state, and
returning once landed."""

import asyncio

from common import connect, main, wait_landed


async def print_altitude(drone):
    previous = None
    async for position in drone.telemetry.position():
        altitude = round(position.relative_altitude_m)
        if altitude != previous:
            previous = altitude
            print(f"Altitude: {altitude}")


async def print_flight_mode(drone):
    async for mode in drone.telemetry.flight_mode():
        print(f"Flight mode: {mode}")


async def run():
    drone = await connect()
    tasks = [asyncio.ensure_future(print_altitude(drone)), asyncio.ensure_future(print_flight_mode(drone))]
    print("-- Arming")
    await drone.action.arm()
    print("-- Taking off")
    await drone.action.set_takeoff_altitude(8.0)
    await drone.action.takeoff()
    await asyncio.sleep(3)
    print("-- Landing")
    await drone.action.land()
    await wait_landed(drone)
    for t in tasks:
        t.cancel()


main(run)
