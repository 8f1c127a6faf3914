"""offboard_position_ned: an initial setpoint, offboard started, four positions in the local NED
frame (yaw and east not flown), offboard stopped."""

import asyncio

from mavsdk.offboard import OffboardError, PositionNedYaw

from common import connect, main


async def run():
    drone = await connect()
    print("-- Arming")
    await drone.action.arm()
    print("-- Setting initial setpoint")
    await drone.offboard.set_position_ned(PositionNedYaw(0.0, 0.0, 0.0, 0.0))
    print("-- Starting offboard")
    try:
        await drone.offboard.start()
    except OffboardError as error:
        print(f"Starting offboard mode failed with error code: {error._result.result}")
        await drone.action.disarm()
        raise
    for north, east, down, yaw, wait in [(0.0, 0.0, -5.0, 0.0, 4), (5.0, 0.0, -5.0, 90.0, 6),
                                         (5.0, 10.0, -10.0, 90.0, 6), (0.0, 10.0, 0.0, 180.0, 8)]:
        print(f"-- Go {north} m North, {east} m East, {down} m Down")
        await drone.offboard.set_position_ned(PositionNedYaw(north, east, down, yaw))
        await asyncio.sleep(wait)
    print("-- Stopping offboard")
    await drone.offboard.stop()


main(run)
