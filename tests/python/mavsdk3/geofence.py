"""geofence: an inclusion polygon 0.0001° around home uploaded (about ±11 m north, ±7.5 m east)."""

from mavsdk.geofence import FenceType, GeofenceData, Point, Polygon

from common import connect, main


async def run():
    drone = await connect()
    async for home in drone.telemetry.home():
        lat, lon = home.latitude_deg, home.longitude_deg
        break
    corners = [Point(lat - 0.0001, lon - 0.0001), Point(lat + 0.0001, lon - 0.0001),
               Point(lat + 0.0001, lon + 0.0001), Point(lat - 0.0001, lon + 0.0001)]
    print("-- Uploading geofence")
    await drone.geofence.upload_geofence(GeofenceData([Polygon(corners, FenceType.INCLUSION)], []))
    print("-- Geofence uploaded")
    await drone.action.arm()


main(run)
