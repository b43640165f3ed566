#!/usr/bin/env python3
"""Turn a run's tlog (`reforest sim --tlog run.tlog`, or MAVProxy's) into a CSV of positions
and seed drops: one row per GLOBAL_POSITION_INT of an autopilot, and one per drop (the
vehicle's "Seed released" STATUSTEXT) at the drone's last position.

Example: python3 examples/tlog_to_csv.py run.tlog run.csv
"""

import argparse
import csv
import sys

from pymavlink import mavutil


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("tlog", help="the recording")
    ap.add_argument("csv", nargs="?", help="where to write (standard output if left out)")
    args = ap.parse_args()

    log = mavutil.mavlink_connection(args.tlog)
    out = open(args.csv, "w", newline="") if args.csv else sys.stdout
    w = csv.writer(out)
    w.writerow(["time_s", "sysid", "event", "lat_deg", "lon_deg", "alt_amsl_m", "rel_alt_m"])
    last, rows, drops = {}, 0, 0
    while True:
        msg = log.recv_match()
        if msg is None:
            break
        if msg.get_srcComponent() != 1:
            continue
        sysid, t = msg.get_srcSystem(), msg.get_type()
        if t == "GLOBAL_POSITION_INT":
            last[sysid] = (msg.lat * 1e-7, msg.lon * 1e-7, msg.alt / 1000.0, msg.relative_alt / 1000.0)
            w.writerow([f"{msg._timestamp:.3f}", sysid, "position", *(f"{v:.7f}" for v in last[sysid][:2]),
                        f"{last[sysid][2]:.2f}", f"{last[sysid][3]:.2f}"])
            rows += 1
        elif t == "STATUSTEXT" and msg.text.startswith("Seed released") and sysid in last:
            w.writerow([f"{msg._timestamp:.3f}", sysid, "drop", *(f"{v:.7f}" for v in last[sysid][:2]),
                        f"{last[sysid][2]:.2f}", f"{last[sysid][3]:.2f}"])
            drops += 1
    if args.csv:
        out.close()
    print(f"{rows} positions and {drops} drops from {len(last)} drones", file=sys.stderr)


if __name__ == "__main__":
    main()
