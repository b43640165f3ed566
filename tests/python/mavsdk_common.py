"""What the MAVSDK-Python test clients share: bounded waits, distances on the globe, and the
connection up to health_all_ok with every STATUSTEXT collected."""

import asyncio
import math
import sys

from mavsdk import System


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
