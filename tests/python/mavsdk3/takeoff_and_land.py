"""takeoff_and_land: arm, take off, wait, land."""

import asyncio

from common import connect, main


async def run():
    drone = await connect()
    print("-- Arming")
    await drone.action.arm()
    print("-- Taking off")
    await drone.action.takeoff()
    await asyncio.sleep(3)
    print("-- Landing")
    await drone.action.land()


main(run)
