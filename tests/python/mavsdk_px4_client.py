"""MAVSDK-Python (3.x, with its bundled mavsdk_server) flies vehicle 1 of
`reforest sim --autopilot px4` as it would fly PX4 SITL: connect, health, Hold at boot, INT32
and float parameters (PX4's bytewise encoding), arm, take off to MIS_TAKEOFF_ALT (set by
`set_takeoff_altitude`), go to a location, offboard body velocity (forward and yaw rate, at
MAVSDK's 20 Hz), offboard stop into Hold, upload and fly a three-waypoint mission with a
gripper release (PX4's numbering: item 0 is the first waypoint, home is no mission item),
return to launch, land and the auto-disarm. Every wait is bounded; prints one "ok:" line per
step, exits non-zero on a failure.

Usage: mavsdk_px4_client.py PORT [GRPC_PORT]   (the vehicle's UDP port, 14540 for vehicle 1,
as PX4 SITL's offboard port; the port of the mavsdk_server this starts, 50051 by default)
"""

import asyncio
import sys

from mavsdk_common import (DO_GRIPPER, FRAME_GLOBAL_RELATIVE_ALT_INT, FRAME_MISSION,
                           NAV_WAYPOINT, connected, fail, first, flown_with_a_release, metres,
                           offset, raw_item as item)
from mavsdk.offboard import VelocityBodyYawspeed
from mavsdk.telemetry import FlightMode


async def main(port, grpc_port):
    drone, texts, collector = await connected(port, grpc_port)
    mode = await first(drone.telemetry.flight_mode(), lambda m: True, "flight mode", 10)
    if mode != FlightMode.HOLD:
        fail(f"PX4 boots in Hold, this one in {mode}")
    print("ok: boots in HOLD", flush=True)

    # MAVSDK decodes PX4's INT32 parameters bytewise (by the heartbeat's autopilot).
    sysid = await drone.param.get_param_int("MAV_SYS_ID")
    if sysid != 1:
        fail(f"MAV_SYS_ID read as {sysid}")
    await drone.param.set_param_int("COM_OBL_RC_ACT", 5)
    if await drone.param.get_param_int("COM_OBL_RC_ACT") != 5:
        fail("COM_OBL_RC_ACT did not read back as 5")
    await drone.param.set_param_int("COM_OBL_RC_ACT", 0)
    loss = await drone.param.get_param_float("COM_OF_LOSS_T")
    print(f"ok: params MAV_SYS_ID {sysid}, COM_OBL_RC_ACT set 5 and back, COM_OF_LOSS_T {loss}", flush=True)

    await drone.action.arm()
    print("ok: armed in HOLD", flush=True)
    await drone.action.set_takeoff_altitude(10.0)
    await drone.action.takeoff()
    await first(drone.telemetry.position(), lambda p: p.relative_altitude_m > 9.5, "take-off to 10 m", 60)
    await first(drone.telemetry.flight_mode(), lambda m: m == FlightMode.HOLD, "Hold after the take-off", 20)
    print("ok: took off to MIS_TAKEOFF_ALT 10 m, then HOLD", flush=True)

    here = await first(drone.telemetry.position(), lambda p: True, "position", 10)
    lat, lon = offset(here.latitude_deg, here.longitude_deg, 0.0, 40.0)
    await drone.action.goto_location(lat, lon, here.absolute_altitude_m, float("nan"))
    at = await first(drone.telemetry.position(),
                     lambda p: metres(p.latitude_deg, p.longitude_deg, lat, lon) < 2.0,
                     "goto_location 40 m east", 90)
    print(f"ok: goto_location arrived within {metres(at.latitude_deg, at.longitude_deg, lat, lon):.2f} m", flush=True)

    # Offboard, body frame: MAVSDK needs a setpoint before start() and streams it at 20 Hz.
    await drone.offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0))
    await drone.offboard.start()
    await first(drone.telemetry.flight_mode(), lambda m: m == FlightMode.OFFBOARD, "OFFBOARD", 10)
    start = await first(drone.telemetry.position(), lambda p: True, "position", 10)
    yaw0 = (await first(drone.telemetry.heading(), lambda h: True, "heading", 10)).heading_deg
    await drone.offboard.set_velocity_body(VelocityBodyYawspeed(3.0, 0.0, 0.0, 5.0))
    await asyncio.sleep(4.0)
    moved = await first(drone.telemetry.position(), lambda p: True, "position", 10)
    yaw1 = (await first(drone.telemetry.heading(), lambda h: True, "heading", 10)).heading_deg
    d = metres(start.latitude_deg, start.longitude_deg, moved.latitude_deg, moved.longitude_deg)
    turned = (yaw1 - yaw0) % 360.0
    if d < 3.0 or not 10.0 < turned < 180.0:
        fail(f"offboard body velocity: moved {d:.1f} m, turned {turned:.0f} deg")
    mode = await first(drone.telemetry.flight_mode(), lambda m: True, "flight mode", 10)
    if mode != FlightMode.OFFBOARD:
        fail(f"left OFFBOARD while MAVSDK streamed setpoints: {mode}")
    print(f"ok: offboard body velocity moved {d:.1f} m and turned {turned:.0f} deg clockwise", flush=True)
    await drone.offboard.stop()
    await first(drone.telemetry.flight_mode(), lambda m: m == FlightMode.HOLD, "Hold after offboard stop", 10)
    print("ok: offboard stop: HOLD", flush=True)

    # A mission, the PX4 way: no home item, the first waypoint is item 0.
    here = await first(drone.telemetry.position(), lambda p: True, "position", 10)
    base = (here.latitude_deg, here.longitude_deg)
    wps = [offset(*base, 30.0, 0.0), offset(*base, 30.0, -30.0), offset(*base, 0.0, -30.0)]
    items = [
        item(0, NAV_WAYPOINT, FRAME_GLOBAL_RELATIVE_ALT_INT, (0, 0, 0, 0), (*wps[0], 12.0)),
        item(1, DO_GRIPPER, FRAME_MISSION, (1, 0, 0, 0), (0.0, 0.0, 0.0)),
        item(2, NAV_WAYPOINT, FRAME_GLOBAL_RELATIVE_ALT_INT, (0, 0, 0, 0), (*wps[1], 12.0)),
        item(3, NAV_WAYPOINT, FRAME_GLOBAL_RELATIVE_ALT_INT, (0, 0, 0, 0), (*wps[2], 12.0)),
    ]
    await drone.mission_raw.upload_mission(items)
    got = await drone.mission_raw.download_mission()
    if [(i.seq, i.command, i.x, i.y) for i in got] != [(i.seq, i.command, i.x, i.y) for i in items]:
        fail(f"download gave {[(i.seq, i.command) for i in got]}")
    print(f"ok: mission uploaded and downloaded ({len(got)} items from 0, no home item)", flush=True)
    await drone.mission_raw.start_mission()
    await first(drone.telemetry.flight_mode(), lambda m: m == FlightMode.MISSION, "Mission mode", 10)
    await flown_with_a_release(drone, texts, 3, wps[2])

    await drone.action.return_to_launch()
    await first(drone.telemetry.flight_mode(), lambda m: m == FlightMode.RETURN_TO_LAUNCH, "Return", 10)
    await first(drone.telemetry.armed(), lambda a: not a, "Return, land and the auto-disarm", 180)
    home = await first(drone.telemetry.home(), lambda p: True, "home", 10)
    end = await first(drone.telemetry.position(), lambda p: True, "position", 10)
    off = metres(end.latitude_deg, end.longitude_deg, home.latitude_deg, home.longitude_deg)
    if off > 3.0:
        fail(f"landed {off:.1f} m from home")
    if not any("Disarmed by landing" in t for t in texts):
        fail(f"no auto-disarm after the landing in the texts: {texts}")
    print(f"ok: RTL landed {off:.1f} m from home and auto-disarmed", flush=True)
    collector.cancel()


if __name__ == "__main__":
    asyncio.run(main(int(sys.argv[1]) if len(sys.argv) > 1 else 14540,
                     int(sys.argv[2]) if len(sys.argv) > 2 else 50051))
    sys.exit(0)
