#!/usr/bin/env python3
"""MAVLink 2 signing against `reforest sim --signing-key`, with pymavlink's own signing.

Signed PARAM_SETs take effect; unsigned ones, ones signed with another key, and a recorded
signed frame sent again (a replay) have no effect: the parameter is read back after each.
Every vehicle frame received is signed. Every wait is bounded; exit code 0 means every check
held. Usage: signing_client.py --connect udpin:127.0.0.1:PORT --passphrase WORDS
"""
import argparse
import hashlib
import os
import time

os.environ["MAVLINK20"] = "1"  # Signing is MAVLink 2; pymavlink speaks 1 unless told.
from pymavlink import mavutil  # noqa: E402

from gcs import connect, fail  # noqa: E402

mavlink = mavutil.mavlink
PARAM = b"WPNAV_SPEED"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--connect", required=True)
    ap.add_argument("--passphrase", required=True)
    args = ap.parse_args()
    key = hashlib.sha256(args.passphrase.encode()).digest()
    wrong = hashlib.sha256(b"not the key").digest()

    m = connect(args.connect)
    m.setup_signing(key, sign_outgoing=True)
    hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=15)
    if hb is None:
        fail("no heartbeat")
    if not hb._signed:
        fail("the vehicle's heartbeat is not signed")
    print("ok: the vehicle's frames are signed", flush=True)
    m.target_system, m.target_component = 1, 1

    def value():
        """The parameter as the vehicle reports it now (a fresh PARAM_VALUE)."""
        for _ in range(5):
            # Older answers (to a PARAM_SET, to an earlier read) are not this one.
            while m.recv_match(blocking=False) is not None:
                pass
            m.mav.param_request_read_send(1, 1, PARAM, -1)
            end = time.time() + 3
            while time.time() < end:
                p = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
                if p is not None and p.param_id == PARAM.decode():
                    return p.param_value
        fail("no PARAM_VALUE")

    def set_param(v):
        m.mav.param_set_send(1, 1, PARAM, v, mavlink.MAV_PARAM_TYPE_REAL32)
        time.sleep(0.3)

    set_param(700.0)
    if value() != 700.0:
        fail("a signed PARAM_SET did not take effect")
    print("ok: signed PARAM_SET takes effect", flush=True)

    m.mav.signing.sign_outgoing = False
    set_param(800.0)
    m.mav.signing.sign_outgoing = True
    if value() != 700.0:
        fail("an unsigned PARAM_SET took effect")
    print("ok: unsigned PARAM_SET has no effect", flush=True)

    m.setup_signing(wrong, sign_outgoing=True)
    set_param(900.0)
    m.setup_signing(key, sign_outgoing=True)
    if value() != 700.0:
        fail("a PARAM_SET signed with another key took effect")
    print("ok: a wrongly signed PARAM_SET has no effect", flush=True)

    # Record a signed frame, let a newer one through, then send the recorded one again.
    recorded = m.mav.param_set_encode(1, 1, PARAM, 750.0, mavlink.MAV_PARAM_TYPE_REAL32).pack(m.mav)
    m.write(recorded)
    time.sleep(0.3)
    if value() != 750.0:
        fail("the recorded signed PARAM_SET did not take effect the first time")
    set_param(700.0)
    if value() != 700.0:
        fail("a signed PARAM_SET did not take effect")
    m.write(recorded)
    time.sleep(0.3)
    if value() != 700.0:
        fail("a replayed signed PARAM_SET took effect")
    print("ok: a replayed PARAM_SET has no effect", flush=True)


if __name__ == "__main__":
    main()
