"""What the MAVSDK-Python test clients share: bounded waits, distances on the globe, the
connection up to health_all_ok with every STATUSTEXT collected, and raw mission items with the
check that a mission with a gripper release was flown."""

import asyncio
import math
import sys

from mavsdk import System
from mavsdk.mission_raw import MissionItem

# MAV_CMD numbers and frames for raw missions (both autopilots fly DO_GRIPPER in missions).
NAV_WAYPOINT, NAV_RETURN_TO_LAUNCH, NAV_TAKEOFF, DO_GRIPPER = 16, 20, 22, 211
FRAME_GLOBAL_RELATIVE_ALT_INT, FRAME_MISSION = 6, 2


def raw_item(seq, command, frame, params, lat_lon_alt):
    """A mission_raw item; MAVSDK wants exactly one marked current: the first."""
    la, lo, alt = lat_lon_alt
    return MissionItem(seq, frame, command, int(seq == 0), 1, *params,
                       int(round(la * 1e7)), int(round(lo * 1e7)), alt, 0)


async def flown_with_a_release(drone, texts, last_seq, last_wp):
    """Waits for mission progress to reach `last_seq` and the drone to be within 2.5 m of
    `last_wp` (lat, lon), and checks a seed was released on the way; prints "ok:" lines."""
    progress = await first(drone.mission_raw.mission_progress(),
                           lambda p: p.current >= last_seq, "mission progress", 120)
    await first(drone.telemetry.position(),
                lambda p: metres(p.latitude_deg, p.longitude_deg, *last_wp) < 2.5,
                "the last waypoint", 90)
    print(f"ok: mission flown to item {progress.current} of {progress.total}", flush=True)
    if not any("Seed released" in t for t in texts):
        fail(f"the mission's DO_GRIPPER released no seed: {texts}")
    print("ok: the gripper released the seed on the way", flush=True)


def fail(why):
    print(f"FAIL: {why}", flush=True)
    sys.exit(1)


async def first(stream, pred, what, limit_s):
    """The first item of `stream` for which `pred` holds, within `limit_s` seconds."""

    async def scan():
        async for x in stream:
            if pred(x):
                return x

    try:
        return await asyncio.wait_for(scan(), limit_s)
    except asyncio.TimeoutError:
        fail(f"{what}: nothing within {limit_s} s")


def metres(a_lat, a_lon, b_lat, b_lon):
    north = math.radians(b_lat - a_lat) * 6_371_000.0
    east = math.radians(b_lon - a_lon) * 6_371_000.0 * math.cos(math.radians(a_lat))
    return math.hypot(north, east)


def offset(lat, lon, north_m, east_m):
    return (lat + math.degrees(north_m / 6_371_000.0),
            lon + math.degrees(east_m / (6_371_000.0 * math.cos(math.radians(lat)))))


async def connected(port, grpc_port):
    """A System on the vehicle's UDP `port` (mavsdk_server on `grpc_port`), connected and
    healthy, the list its STATUSTEXTs are appended to, and the task that appends them (cancel
    it at the end); prints "ok: connected" and "ok: health_all_ok"."""
    drone = System(port=grpc_port)
    await drone.connect(system_address=f"udpin://127.0.0.1:{port}")
    await first(drone.core.connection_state(), lambda s: s.is_connected, "connection", 30)
    print("ok: connected", flush=True)
    texts = []

    async def collect():
        async for t in drone.telemetry.status_text():
            texts.append(t.text)

    collector = asyncio.ensure_future(collect())
    await first(drone.telemetry.health_all_ok(), bool, "health_all_ok", 30)
    print("ok: health_all_ok", flush=True)
    return drone, texts, collector
