#!/usr/bin/env python3
"""Watch the whole swarm from the ground-station port: one line per drone, once a second, with
its mode, arming, position, battery and whether it holds a seed (the simulator's
NAMED_VALUE_INT "SEED").

Example: python3 examples/watch_swarm.py --connect udpin:127.0.0.1:14550 --seconds 10
"""

import argparse
import time

from pymavlink import mavutil


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--connect", default="udpin:127.0.0.1:14550", help="where the swarm's GCS traffic arrives")
    ap.add_argument("--seconds", type=float, default=30.0, help="how long to watch")
    args = ap.parse_args()

    link = mavutil.mavlink_connection(args.connect, source_system=255)
    drones = {}  # sysid -> what we know
    end = time.monotonic() + args.seconds
    next_print = time.monotonic() + 1.0
    while time.monotonic() < end:
        m = link.recv_match(blocking=True, timeout=0.2)
        if m is not None and m.get_srcComponent() == 1:
            d = drones.setdefault(m.get_srcSystem(), {})
            t = m.get_type()
            if t == "HEARTBEAT":
                d["mode"] = mavutil.mode_string_v10(m)
                d["armed"] = bool(m.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            elif t == "GLOBAL_POSITION_INT":
                d["pos"] = (m.lat * 1e-7, m.lon * 1e-7, m.relative_alt / 1000.0)
            elif t == "BATTERY_STATUS":
                d["battery"] = m.battery_remaining
            elif t == "NAMED_VALUE_INT" and m.name.rstrip("\0") == "SEED":
                d["seed"] = bool(m.value)
        if time.monotonic() >= next_print:
            next_print += 1.0
            for sysid in sorted(drones):
                d = drones[sysid]
                lat, lon, alt = d.get("pos", (float("nan"),) * 3)
                print(f"drone {sysid:3d}  {d.get('mode', '?'):10s} {'ARMED' if d.get('armed') else 'disarmed':8s} "
                      f"{lat:11.7f} {lon:12.7f} {alt:6.1f} m  battery {d.get('battery', '?'):>3}%  "
                      f"seed {'yes' if d.get('seed') else 'no'}", flush=True)
    if not drones:
        raise SystemExit(f"no drone heard on {args.connect} in {args.seconds:.0f} s")


if __name__ == "__main__":
    main()
