#!/usr/bin/env python3
"""Reads a .tlog with pymavlink and prints per-type counts as JSON, checking timestamps.

Usage: read_tlog.py FILE. Exit 1 if the file has no messages or time goes backwards.
"""
import json
import sys

from pymavlink import mavutil

log = mavutil.mavlink_connection(sys.argv[1], dialect="ardupilotmega")
counts, systems, last = {}, set(), 0.0
while True:
    m = log.recv_match(blocking=False)
    if m is None:
        break
    if m.get_type() == "BAD_DATA":
        counts["BAD_DATA"] = counts.get("BAD_DATA", 0) + 1
        continue
    t = getattr(m, "_timestamp", 0.0)
    if t + 1e-6 < last:
        print(f"time goes backwards: {t} after {last}")
        sys.exit(1)
    last = t
    counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
    systems.add(m.get_srcSystem())
if not counts:
    print("no messages")
    sys.exit(1)
print(json.dumps({"counts": counts, "systems": sorted(systems)}))
