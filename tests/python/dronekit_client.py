"""dronekit (dronekit2 on PyPI) flies vehicle 1 of `reforest sim` as it would an ArduCopter:
wait_ready(True), is_armable, GUIDED, arm, simple_takeoff, simple_goto 30 m north,
commands.download() (home as item 0), RTL, land and disarm. Every wait is bounded; prints one
"ok:" line per step, exits non-zero on a failure.

Usage: dronekit_client.py PORT   (the vehicle's UDP port, 14540 for vehicle 1)
"""

import math
import sys
import time

from dronekit import LocationGlobalRelative, VehicleMode, connect


def fail(why):
    print(f"FAIL: {why}", flush=True)
    sys.exit(1)


def until(pred, what, limit_s):
    end = time.monotonic() + limit_s
    while time.monotonic() < end:
        if pred():
            return
        time.sleep(0.1)
    fail(f"{what}: not within {limit_s} s")


def metres(a, b):
    north = math.radians(b.lat - a.lat) * 6_371_000.0
    east = math.radians(b.lon - a.lon) * 6_371_000.0 * math.cos(math.radians(a.lat))
    return math.hypot(north, east)


def main(port):
    v = connect(f"udpin:127.0.0.1:{port}", wait_ready=True, timeout=60, heartbeat_timeout=30)
    print(f"ok: wait_ready(True): mode {v.mode.name}, GPS fix {v.gps_0.fix_type}, "
          f"{v.gps_0.satellites_visible} satellites", flush=True)
    until(lambda: v.is_armable, "is_armable", 30)
    if not v.ekf_ok:
        fail("ekf_ok is False")
    print("ok: is_armable and ekf_ok", flush=True)

    v.mode = VehicleMode("GUIDED")
    until(lambda: v.mode.name == "GUIDED", "GUIDED", 10)
    v.armed = True
    until(lambda: v.armed, "armed", 10)
    v.simple_takeoff(10)
    until(lambda: v.location.global_relative_frame.alt > 9.5, "simple_takeoff to 10 m", 60)
    print(f"ok: simple_takeoff to {v.location.global_relative_frame.alt:.1f} m", flush=True)

    here = v.location.global_relative_frame
    target = LocationGlobalRelative(here.lat + math.degrees(30.0 / 6_371_000.0), here.lon, 10)
    v.simple_goto(target)
    until(lambda: metres(v.location.global_relative_frame, target) < 2.0,
          "simple_goto 30 m north", 60)
    print(f"ok: simple_goto arrived within "
          f"{metres(v.location.global_relative_frame, target):.2f} m", flush=True)

    cmds = v.commands
    cmds.download()
    cmds.wait_ready(timeout=30)
    home = v.home_location
    if home is None:
        fail("no home location after commands.download()")
    print(f"ok: commands.download(): {cmds.count} items, home {home.lat:.6f} {home.lon:.6f}",
          flush=True)

    v.mode = VehicleMode("RTL")
    until(lambda: not v.armed, "RTL, land and disarm", 120)
    off = metres(v.location.global_frame, home)
    if off > 3.0:
        fail(f"landed {off:.1f} m from home")
    print(f"ok: RTL landed {off:.1f} m from home and disarmed", flush=True)
    v.close()


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 14540)
    sys.exit(0)
