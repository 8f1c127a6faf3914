"""mission_import: QGroundControl's example-mission.plan imported, uploaded with its rally points,
flown to its end (its RTL lands)."""

from pathlib import Path

from common import connect, main, wait_landed


async def run():
    drone = await connect()
    plan = Path(__file__).parent.parent / "data" / "example-mission.plan"
    imported = await drone.mission_raw.import_qgroundcontrol_mission(str(plan))
    print(f"{len(imported.mission_items)} mission items and {len(imported.rally_items)} rally points imported")
    await drone.mission_raw.upload_mission(imported.mission_items)
    await drone.mission_raw.upload_rally_points(imported.rally_items)
    print("-- Mission uploaded")
    await drone.action.arm()
    await drone.mission_raw.start_mission()
    await wait_landed(drone)


main(run)
