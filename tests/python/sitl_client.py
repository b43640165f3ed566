#!/usr/bin/env python3
"""Independent-client check of `reforest sim` with pymavlink, as a GCS would fly it.

Connects to the GCS endpoint, sees every vehicle's heartbeat, reads the parameter list,
switches vehicle 1 to GUIDED, arms, takes off to 10 m, flies body-frame 5 m/s forward for
3 s of simulated time and checks the position moved that way, drops the seed (ACCEPTED),
reads a camera frame, and checks that a second drop FAILS. Every wait is bounded; exit code
0 means every check held. Usage: sitl_client.py --connect udpin:127.0.0.1:PORT --drones N
"""
import argparse
import math
import time

from pymavlink import mavutil

from gcs import connect, fail

mavlink = mavutil.mavlink


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--connect", required=True)
    ap.add_argument("--drones", type=int, default=3)
    ap.add_argument("--timeout", type=float, default=60.0)
    args = ap.parse_args()

    m = connect(args.connect)
    deadline = time.time() + args.timeout

    def recv(types, cond=lambda msg: True, limit=15.0):
        end = min(time.time() + limit, deadline)
        while time.time() < end:
            msg = m.recv_match(type=types, blocking=True, timeout=0.5)
            if msg is not None and cond(msg):
                return msg
        return None

    def beat():
        m.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    # 1. Every vehicle's heartbeat, from the autopilot component, as an ArduCopter.
    seen = set()
    while len(seen) < args.drones:
        hb = recv("HEARTBEAT", lambda h: h.get_srcComponent() == 1)
        if hb is None:
            fail(f"heartbeats seen from {sorted(seen)}, expected systems 1..{args.drones}")
        if hb.type != mavlink.MAV_TYPE_QUADROTOR or hb.autopilot != mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
            fail(f"heartbeat type {hb.type} autopilot {hb.autopilot}")
        seen.add(hb.get_srcSystem())
    print(f"ok: heartbeats from systems {sorted(seen)}")
    beat()
    m.target_system, m.target_component = 1, 1

    # 2. The parameter list.
    m.mav.param_request_list_send(1, 1)
    params = {}
    count = None
    while count is None or len(params) < count:
        pv = recv("PARAM_VALUE", lambda p: p.get_srcSystem() == 1)
        if pv is None:
            fail(f"parameter list incomplete: {len(params)} of {count}")
        count = pv.param_count
        params[pv.param_id] = pv.param_value
    for name in ("SYSID_THISMAV", "GUID_TIMEOUT", "FS_GCS_ENABLE", "GRIPPER_ENABLE"):
        if name not in params:
            fail(f"parameter {name} missing from {sorted(params)}")
    print(f"ok: {len(params)} parameters, GUID_TIMEOUT={params['GUID_TIMEOUT']}")

    def command(cmd, *p):
        p = list(p) + [0.0] * (7 - len(p))
        m.mav.command_long_send(1, 1, cmd, 0, *p)
        ack = recv("COMMAND_ACK", lambda a: a.command == cmd and a.get_srcSystem() == 1)
        if ack is None:
            fail(f"no COMMAND_ACK for command {cmd}")
        return ack.result

    # Faster telemetry for the checks below.
    for msg_id in (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mavlink.MAVLINK_MSG_ID_ATTITUDE):
        if command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 100000) != mavlink.MAV_RESULT_ACCEPTED:
            fail("SET_MESSAGE_INTERVAL refused")

    # 3. GUIDED, arm, take off to 10 m.
    if command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4) != mavlink.MAV_RESULT_ACCEPTED:
        fail("GUIDED refused")
    if command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) != mavlink.MAV_RESULT_ACCEPTED:
        fail("arming refused")
    if command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, float("nan"), 0, 0, 10) != mavlink.MAV_RESULT_ACCEPTED:
        fail("take-off refused")
    up = recv("GLOBAL_POSITION_INT", lambda g: g.get_srcSystem() == 1 and g.relative_alt > 9000, limit=40)
    if up is None:
        fail("did not reach 10 m")
    hb = recv("HEARTBEAT", lambda h: h.get_srcSystem() == 1 and h.get_srcComponent() == 1)
    if hb.custom_mode != 4 or not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED:
        fail(f"expected armed GUIDED, heartbeat says mode {hb.custom_mode} base {hb.base_mode}")
    print(f"ok: GUIDED, armed, at {up.relative_alt / 1000:.1f} m")

    # 4. Body-frame 5 m/s forward for 3 s of simulated time.
    att = recv("ATTITUDE", lambda a: a.get_srcSystem() == 1)
    start = recv("LOCAL_POSITION_NED", lambda p: p.get_srcSystem() == 1)
    t0 = start.time_boot_ms
    last = start
    while last.time_boot_ms - t0 < 3000:
        beat()
        m.mav.set_position_target_local_ned_send(
            last.time_boot_ms, 1, 1, mavlink.MAV_FRAME_BODY_NED, 0x05C7, 0, 0, 0, 5.0, 0, 0, 0, 0, 0, 0, 0)
        nxt = recv("LOCAL_POSITION_NED", lambda p: p.get_srcSystem() == 1 and p.time_boot_ms > last.time_boot_ms, limit=5)
        if nxt is None:
            fail("telemetry stopped while flying")
        last = nxt
    dn, de = last.x - start.x, last.y - start.y
    along = dn * math.cos(att.yaw) + de * math.sin(att.yaw)
    across = -dn * math.sin(att.yaw) + de * math.cos(att.yaw)
    if not (8.0 < along < 16.0) or abs(across) > 1.0:
        fail(f"moved {along:.1f} m forward, {across:.1f} m sideways; expected about 12 forward, 0 sideways")
    print(f"ok: flew {along:.1f} m forward ({across:.2f} m sideways) in {(last.time_boot_ms - t0) / 1000:.1f} s")

    # 5. Drop the seed.
    if command(mavlink.MAV_CMD_DO_GRIPPER, 1, 0) != mavlink.MAV_RESULT_ACCEPTED:
        fail("first drop not ACCEPTED")
    print("ok: seed drop ACCEPTED")

    # 6. A camera frame over the image transmission protocol.
    hs = recv("DATA_TRANSMISSION_HANDSHAKE", lambda h: h.get_srcSystem() == 1 and h.get_srcComponent() == 100)
    if hs is None or (hs.width, hs.height, hs.size, hs.packets) != (16, 16, 256, 2):
        fail(f"bad handshake {hs}")
    data = b""
    for seq in range(hs.packets):
        pkt = recv("ENCAPSULATED_DATA", lambda e: e.get_srcSystem() == 1 and e.seqnr == seq, limit=5)
        if pkt is None:
            fail(f"camera packet {seq} missing")
        data += bytes(pkt.data)
    pixels = data[:256]
    if len(set(pixels)) < 2:
        fail("camera frame is flat")
    print(f"ok: camera frame 16x16, grey {min(pixels)}..{max(pixels)}")

    # 7. A second drop fails: there is no seed any more.
    recv("STATUSTEXT", lambda s: "Seed released" in s.text, limit=5)
    if command(mavlink.MAV_CMD_DO_GRIPPER, 1, 0) != mavlink.MAV_RESULT_FAILED:
        fail("second drop did not FAIL")
    print("ok: second drop FAILED")
    print("all checks passed")


if __name__ == "__main__":
    main()
