"""Reads a `reforest sim` tlog with pymavlink and prints, as JSON, what a mission flight left
in it: MISSION_ITEM_REACHED sequence numbers, STATUSTEXTs, the custom modes seen, whether the
vehicle disarmed at the end, and how close vehicle 1 came to each LAT,LON given.

Usage: mission_probe.py TLOG [LAT,LON ...]
"""

import json
import math
import sys

from pymavlink import mavutil


def metres(a_lat, a_lon, b_lat, b_lon):
    north = math.radians(b_lat - a_lat) * 6_371_000.0
    east = math.radians(b_lon - a_lon) * 6_371_000.0 * math.cos(math.radians(a_lat))
    return math.hypot(north, east)


def main():
    log = mavutil.mavlink_connection(sys.argv[1])
    points = [tuple(float(v) for v in p.split(",")) for p in sys.argv[2:]]
    closest = [math.inf] * len(points)
    reached, texts, modes, acks, armed = [], [], [], [], None
    while True:
        m = log.recv_match()
        if m is None:
            break
        if m.get_srcSystem() != 1 or m.get_srcComponent() != 1:
            continue
        t = m.get_type()
        if t == "MISSION_ITEM_REACHED":
            reached.append(m.seq)
        elif t == "STATUSTEXT":
            texts.append(m.text)
        elif t == "MISSION_ACK":
            acks.append(m.type)
        elif t == "HEARTBEAT":
            if not modes or modes[-1] != m.custom_mode:
                modes.append(m.custom_mode)
            armed = bool(m.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        elif t == "GLOBAL_POSITION_INT":
            for k, (lat, lon) in enumerate(points):
                closest[k] = min(closest[k], metres(m.lat * 1e-7, m.lon * 1e-7, lat, lon))
    print(json.dumps({"reached": reached, "texts": texts, "modes": modes, "acks": acks,
                      "armed_at_end": armed, "closest_m": closest}))


if __name__ == "__main__":
    main()
