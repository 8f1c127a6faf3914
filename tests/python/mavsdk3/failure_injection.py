"""failure_injection: failure injection enabled (SYS_FAILURE_EN), arm, take off, 20 m up, a GPS
failure injected, failure injection disabled again."""

import asyncio

from mavsdk.failure import FailureType, FailureUnit

from common import connect, main


async def run():
    drone = await connect()
    print("-- Enabling failure injection")
    await drone.param.set_param_int("SYS_FAILURE_EN", 1)
    print("-- Arming")
    await drone.action.arm()
    print("-- Taking off")
    await drone.action.takeoff()
    await asyncio.sleep(2)
    async for position in drone.telemetry.position():
        lat, lon, alt = position.latitude_deg, position.longitude_deg, position.absolute_altitude_m
        break
    print("-- Flying up")
    await drone.action.goto_location(lat, lon, alt + 20.0, 0)
    await asyncio.sleep(2)
    print("-- Injecting GPS failure")
    await drone.failure.inject(FailureUnit.SENSOR_GPS, FailureType.OFF, instance=0)
    await asyncio.sleep(2)
    print("-- Disabling failure injection")
    await drone.param.set_param_int("SYS_FAILURE_EN", 0)


main(run)
