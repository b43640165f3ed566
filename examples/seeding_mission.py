#!/usr/bin/env python3
"""The industry's way of seeding, beside the learned swarm: a pre-planned route with drop
points, uploaded with the MAVLink mission protocol (MISSION_COUNT, then each MISSION_ITEM_INT
the vehicle asks for) and flown in AUTO: take off, a lawnmower of waypoints with a DO_GRIPPER
release at each drop point, return and land.

Example: python3 examples/seeding_mission.py --connect udpin:127.0.0.1:14540 --rows 2 --spacing 25
"""

import argparse
import math
import time

from pymavlink import mavutil

m = mavutil.mavlink
AUTO, GUIDED = 3, 4
RELATIVE = m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def offset(lat, lon, north_m, east_m):
    return (lat + math.degrees(north_m / 6_371_000.0),
            lon + math.degrees(east_m / (6_371_000.0 * math.cos(math.radians(lat)))))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--connect", default="udpin:127.0.0.1:14540", help="the vehicle's link")
    ap.add_argument("--rows", type=int, default=2, help="lawnmower rows (one drop at the end of the first)")
    ap.add_argument("--spacing", type=float, default=25.0, help="row length and spacing, m")
    ap.add_argument("--altitude", type=float, default=12.0, help="flight height above home, m")
    ap.add_argument("--timeout", type=float, default=180.0, help="give up after this many seconds")
    args = ap.parse_args()
    deadline = time.monotonic() + args.timeout

    link = mavutil.mavlink_connection(args.connect, source_system=255)
    if link.wait_heartbeat(timeout=30) is None:
        raise SystemExit(f"no vehicle on {args.connect}")
    sysid = link.target_system
    home = link.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=10)
    if home is None:
        raise SystemExit("no position")
    lat0, lon0 = home.lat * 1e-7, home.lon * 1e-7

    # (command, params, lat, lon, alt); item 0 is home, as ArduPilot keeps it.
    plan = [(m.MAV_CMD_NAV_WAYPOINT, (0, 0, 0, 0), lat0, lon0, 0.0),
            (m.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, 0), 0.0, 0.0, args.altitude)]
    for row in range(args.rows):
        east = args.spacing if row % 2 == 0 else 0.0
        plan.append((m.MAV_CMD_NAV_WAYPOINT, (0, 0, 0, 0), *offset(lat0, lon0, row * args.spacing, east), args.altitude))
        if row == 0:
            # A drop point: release the seed here (gripper 1, release).
            plan.append((m.MAV_CMD_DO_GRIPPER, (1, m.GRIPPER_ACTION_RELEASE, 0, 0), 0.0, 0.0, 0.0))
    plan.append((m.MAV_CMD_NAV_RETURN_TO_LAUNCH, (0, 0, 0, 0), 0.0, 0.0, 0.0))

    link.mav.mission_count_send(sysid, 1, len(plan))
    while time.monotonic() < deadline:
        msg = link.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], blocking=True, timeout=2)
        if msg is None:
            raise SystemExit("the vehicle stopped asking for items")
        if msg.get_type() == "MISSION_ACK":
            if msg.type != m.MAV_MISSION_ACCEPTED:
                raise SystemExit(f"mission refused: {m.enums['MAV_MISSION_RESULT'][msg.type].name}")
            break
        cmd, p, lat, lon, alt = plan[msg.seq]
        frame = m.MAV_FRAME_MISSION if cmd == m.MAV_CMD_DO_GRIPPER else RELATIVE
        link.mav.mission_item_int_send(sysid, 1, msg.seq, frame, cmd, int(msg.seq == 0), 1, *p,
                                       int(round(lat * 1e7)), int(round(lon * 1e7)), alt)
    print(f"mission of {len(plan)} items accepted", flush=True)

    def set_mode(mode):
        link.mav.command_long_send(sysid, 1, m.MAV_CMD_DO_SET_MODE, 0, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode, 0, 0, 0, 0, 0)

    set_mode(GUIDED)
    link.mav.command_long_send(sysid, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    time.sleep(0.5)
    set_mode(AUTO)
    armed_seen = False
    while time.monotonic() < deadline:
        msg = link.recv_match(type=["MISSION_ITEM_REACHED", "STATUSTEXT", "HEARTBEAT"], blocking=True, timeout=2)
        if msg is None or msg.get_srcComponent() != 1:
            continue
        t = msg.get_type()
        if t == "MISSION_ITEM_REACHED":
            print(f"reached item {msg.seq}: {m.enums['MAV_CMD'][plan[msg.seq][0]].name}", flush=True)
        elif t == "STATUSTEXT":
            print(f"vehicle: {msg.text}", flush=True)
        else:
            armed = bool(msg.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED)
            armed_seen |= armed
            if armed_seen and not armed:
                print("mission flown: landed and disarmed", flush=True)
                return
    raise SystemExit("the mission did not finish in time")


if __name__ == "__main__":
    main()
