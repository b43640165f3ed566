#!/usr/bin/env python3
"""Fly one drone by hand over its own link, as a companion computer would: GUIDED, arm, take
off, fly forward with body-frame velocity setpoints, release the seed, RTL, and wait until it
has landed and disarmed.

Example: python3 examples/fly_by_hand.py --connect udpin:127.0.0.1:14540 --forward 30
"""

import argparse
import math
import time

from pymavlink import mavutil

GUIDED, RTL = 4, 6
# SET_POSITION_TARGET_LOCAL_NED: velocity and yaw rate only (everything else ignored).
VELOCITY_ONLY = 0b0000_0101_1100_0111


def metres(a, b):
    """Horizontal distance between two GLOBAL_POSITION_INTs, m."""
    north = math.radians((b.lat - a.lat) * 1e-7) * 6_371_000.0
    east = math.radians((b.lon - a.lon) * 1e-7) * 6_371_000.0 * math.cos(math.radians(a.lat * 1e-7))
    return math.hypot(north, east)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--connect", default="udpin:127.0.0.1:14540", help="the vehicle's link")
    ap.add_argument("--altitude", type=float, default=10.0, help="take-off height, m")
    ap.add_argument("--forward", type=float, default=30.0, help="metres to fly forward before the drop")
    ap.add_argument("--timeout", type=float, default=120.0, help="give up after this many seconds")
    args = ap.parse_args()
    deadline = time.monotonic() + args.timeout

    link = mavutil.mavlink_connection(args.connect, source_system=255)
    if link.wait_heartbeat(timeout=30) is None:
        raise SystemExit(f"no vehicle on {args.connect}")
    sysid = link.target_system

    def command(cmd, *params):
        p = list(params) + [0.0] * (7 - len(params))
        link.mav.command_long_send(sysid, 1, cmd, 0, *p)
        while time.monotonic() < deadline:
            ack = link.recv_match(type="COMMAND_ACK", blocking=True, timeout=1)
            if ack is not None and ack.command == cmd:
                name = mavutil.mavlink.enums["MAV_RESULT"][ack.result].name
                print(f"{mavutil.mavlink.enums['MAV_CMD'][cmd].name}: {name}", flush=True)
                return ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED
        raise SystemExit("no COMMAND_ACK")

    def position():
        m = link.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=2)
        if m is None:
            raise SystemExit("no position")
        return m

    m = mavutil.mavlink
    if not (command(m.MAV_CMD_DO_SET_MODE, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, GUIDED)
            and command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            and command(m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, args.altitude)):
        raise SystemExit("could not take off")
    while position().relative_alt < (args.altitude - 0.5) * 1000:
        if time.monotonic() > deadline:
            raise SystemExit("take-off timed out")
    print(f"airborne at {args.altitude:.0f} m", flush=True)

    start = position()
    flown = 0.0
    while flown < args.forward and time.monotonic() < deadline:
        link.mav.set_position_target_local_ned_send(0, sysid, 1, m.MAV_FRAME_BODY_NED, VELOCITY_ONLY,
                                                    0, 0, 0, 5.0, 0, 0, 0, 0, 0, 0, 0)
        flown = metres(start, position())
    print(f"flew {flown:.0f} m forward", flush=True)
    command(m.MAV_CMD_DO_GRIPPER, 0, m.GRIPPER_ACTION_RELEASE)
    command(m.MAV_CMD_NAV_RETURN_TO_LAUNCH)
    while time.monotonic() < deadline:
        hb = link.recv_match(type="HEARTBEAT", blocking=True, timeout=2)
        if hb is not None and hb.get_srcComponent() == 1 and not hb.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED:
            print("landed and disarmed", flush=True)
            return
    raise SystemExit("did not land in time")


if __name__ == "__main__":
    main()
