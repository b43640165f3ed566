"""MAVSDK-Python (3.x, with its bundled mavsdk_server) flies vehicle 1 of `reforest sim` as
it would fly an ArduCopter: connect, health, arm from the boot mode, take off, go to a
location 40 m away, upload and fly a three-waypoint mission with a gripper release (a geofence
upload refused on the way: the vehicle keeps none), RTL, land, disarm. Every wait is bounded; prints one "ok:" line per step, exits non-zero on a failure.

Usage: mavsdk_client.py PORT [GRPC_PORT]   (the vehicle's UDP port, 14540 for vehicle 1; the
port of the mavsdk_server this starts, 50051 by default: mavsdk_server binds it on every
interface, it has no option to bind loopback only)
"""

import asyncio
import sys

from mavsdk_common import (DO_GRIPPER, FRAME_GLOBAL_RELATIVE_ALT_INT, FRAME_MISSION,
                           NAV_WAYPOINT, connected, fail, first, flown_with_a_release, metres,
                           offset, raw_item as item)
from mavsdk.geofence import FenceType, GeofenceData, GeofenceError, Point, Polygon


async def main(port, grpc_port):
    drone, texts, collector = await connected(port, grpc_port)
    mode = await first(drone.telemetry.flight_mode(), lambda m: True, "flight mode", 10)
    await drone.action.arm()
    print(f"ok: armed in the boot mode ({mode})", flush=True)

    await drone.action.set_takeoff_altitude(10.0)
    await drone.action.takeoff()
    await first(drone.telemetry.position(), lambda p: p.relative_altitude_m > 9.5, "take-off to 10 m", 60)
    print("ok: took off to 10 m", flush=True)

    here = await first(drone.telemetry.position(), lambda p: True, "position", 10)
    home = await first(drone.telemetry.home(), lambda p: True, "home", 10)
    lat, lon = offset(here.latitude_deg, here.longitude_deg, 0.0, 40.0)
    await drone.action.goto_location(lat, lon, home.absolute_altitude_m + 10.0, float("nan"))
    at = await first(drone.telemetry.position(),
                     lambda p: metres(p.latitude_deg, p.longitude_deg, lat, lon) < 2.0,
                     "goto_location 40 m east", 90)
    print(f"ok: goto_location arrived within {metres(at.latitude_deg, at.longitude_deg, lat, lon):.2f} m", flush=True)

    # A mission, the ArduPilot way: item 0 is home, then waypoints and a gripper release.
    wps = [offset(lat, lon, 30.0, 0.0), offset(lat, lon, 30.0, -30.0), offset(lat, lon, 0.0, -30.0)]
    items = [
        item(0, NAV_WAYPOINT, FRAME_GLOBAL_RELATIVE_ALT_INT, (0, 0, 0, 0),
             (home.latitude_deg, home.longitude_deg, 0.0)),
        item(1, NAV_WAYPOINT, FRAME_GLOBAL_RELATIVE_ALT_INT, (0, 0, 0, 0), (*wps[0], 12.0)),
        item(2, DO_GRIPPER, FRAME_MISSION, (1, 0, 0, 0), (0.0, 0.0, 0.0)),
        item(3, NAV_WAYPOINT, FRAME_GLOBAL_RELATIVE_ALT_INT, (0, 0, 0, 0), (*wps[1], 12.0)),
        item(4, NAV_WAYPOINT, FRAME_GLOBAL_RELATIVE_ALT_INT, (0, 0, 0, 0), (*wps[2], 12.0)),
    ]
    await drone.mission_raw.upload_mission(items)
    print("ok: mission uploaded", flush=True)
    got = await drone.mission_raw.download_mission()
    if len(got) != len(items) or [i.command for i in got[1:]] != [i.command for i in items[1:]]:
        fail(f"download gave {[(i.seq, i.command) for i in got]}")
    print(f"ok: mission downloaded ({len(got)} items, home first)", flush=True)

    # The fence is another mission type: this vehicle keeps none, so an upload is refused
    # (not left to time out), clearing succeeds, and the mission stays as it was.
    corners = [offset(home.latitude_deg, home.longitude_deg, n, e)
               for n, e in ((-150, -150), (150, -150), (150, 150), (-150, 150))]
    polygon = Polygon([Point(la, lo) for la, lo in corners], FenceType.INCLUSION)
    try:
        await drone.geofence.upload_geofence(GeofenceData([polygon], []))
        fail("a geofence upload was accepted, but the vehicle keeps no fences")
    except GeofenceError as e:
        if e._result.result.name == "TIMEOUT":
            fail(f"the geofence upload timed out instead of being refused: {e}")
        print(f"ok: a geofence upload is refused ({e._result.result.name})", flush=True)
    await drone.geofence.clear_geofence()
    again = await drone.mission_raw.download_mission()
    if [i.command for i in again] != [i.command for i in got]:
        fail(f"the fence traffic changed the mission: {[(i.seq, i.command) for i in again]}")
    print("ok: geofence cleared, the mission untouched", flush=True)

    await drone.mission_raw.start_mission()
    await flown_with_a_release(drone, texts, 4, wps[2])

    await drone.action.return_to_launch()
    await first(drone.telemetry.armed(), lambda a: not a, "RTL, land and disarm", 180)
    end = await first(drone.telemetry.position(), lambda p: True, "position", 10)
    off = metres(end.latitude_deg, end.longitude_deg, home.latitude_deg, home.longitude_deg)
    if off > 3.0:
        fail(f"landed {off:.1f} m from home")
    print(f"ok: RTL landed {off:.1f} m from home and disarmed", flush=True)
    collector.cancel()


if __name__ == "__main__":
    asyncio.run(main(int(sys.argv[1]) if len(sys.argv) > 1 else 14540,
                     int(sys.argv[2]) if len(sys.argv) > 2 else 50051))
    sys.exit(0)
