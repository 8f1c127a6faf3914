"""mission: three waypoints at 25 m and 10 m/s, Return after the mission; waits for the landing."""

from mavsdk.mission import MissionItem, MissionPlan

from common import connect, main, wait_landed


def item(lat, lon):
    nan = float("nan")
    return MissionItem(lat, lon, 25, 10, True, nan, nan, MissionItem.CameraAction.NONE, nan, nan, nan, nan, nan,
                       MissionItem.VehicleAction.NONE)


async def run():
    drone = await connect()
    plan = MissionPlan([item(47.398039859999997, 8.5455725400000002),
                        item(47.398036222362471, 8.5450146439425509),
                        item(47.397825620791885, 8.5450092830163271)])
    await drone.mission.set_return_to_launch_after_mission(True)
    print("-- Uploading mission")
    await drone.mission.upload_mission(plan)
    print("-- Arming")
    await drone.action.arm()
    print("-- Starting mission")
    await drone.mission.start_mission()
    await wait_landed(drone)


main(run)
