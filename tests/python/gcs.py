"""What the pymavlink client checks share: a ground station's connection and the way a
check fails (one line on stdout, exit code 1)."""
import sys

from pymavlink import mavutil


def fail(msg):
    print(f"FAIL: {msg}", flush=True)
    sys.exit(1)


def connect(url):
    """A ground station (system 255, component 190) on `url`, ArduPilot's dialect."""
    return mavutil.mavlink_connection(url, source_system=255, source_component=190, dialect="ardupilotmega")
