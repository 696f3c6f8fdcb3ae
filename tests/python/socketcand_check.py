#!/usr/bin/env python3
"""python-can against a socketcand server whose bus echoes every frame back.

Connects with can.Bus(interface='socketcand', ...), sends frames (standard, extended,
empty, 8-byte, and a burst) and expects each to come back unchanged from the bus, since the
server does not send a client its own frames: what arrives is the bus's copy. With --dbc
(non-empty file), also encodes every DBC message with cantools, sends it and decodes the
echo.

Exit status 0 and a last line starting with "OK" on success; 1 and "FAIL ..." otherwise.

  socketcand_check.py --host 127.0.0.1 --port 29536 --channel vcan0 [--dbc rig.dbc]
"""

import argparse
import logging
import os
import sys
import time

import can


def fail(msg):
    print(f"FAIL {msg}", flush=True)
    sys.exit(1)


def recv_expect(bus, want, timeout=2.0):
    deadline = time.monotonic() + timeout
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            fail(f"no echo of {want} within {timeout} s")
        got = bus.recv(timeout=left)
        if got is None:
            continue
        if got.is_error_frame:
            continue
        if (got.arbitration_id, got.is_extended_id, bytes(got.data)) != (
            want.arbitration_id,
            want.is_extended_id,
            bytes(want.data),
        ):
            fail(f"sent {want}, got {got}")
        return got


def signal_value(sig):
    """A value in range for `sig`, as cantools wants it for encode()."""
    lo = sig.minimum if sig.minimum is not None else None
    hi = sig.maximum if sig.maximum is not None else None
    v = sig.initial if getattr(sig, "initial", None) is not None else 0
    if lo is not None and v < lo:
        v = lo
    if hi is not None and v > hi:
        v = hi
    if sig.choices and v not in [float(k) for k in sig.choices]:
        v = next(iter(sig.choices))
    return v


def check_dbc(bus, path):
    import cantools

    db = cantools.database.load_file(path)
    done = 0
    skipped = []
    for msg in db.messages:
        if msg.length > 8 or msg.is_container or any(s.multiplexer_ids for s in msg.signals):
            skipped.append(msg.name)
            continue
        values = {s.name: signal_value(s) for s in msg.signals}
        try:
            data = msg.encode(values, scaling=True, strict=True)
        except Exception as exc:  # noqa: BLE001 - report which message and go on
            skipped.append(f"{msg.name} ({exc})")
            continue
        out = can.Message(
            arbitration_id=msg.frame_id, is_extended_id=msg.is_extended_frame, data=data
        )
        bus.send(out)
        got = recv_expect(bus, out)
        decoded = db.decode_message(got.arbitration_id, got.data, decode_choices=False)
        for name, v in values.items():
            if abs(float(decoded[name]) - float(v)) > 1e-6 + 1e-6 * abs(float(v)):
                fail(f"DBC {msg.name}.{name}: sent {v}, decoded {decoded[name]}")
        done += 1
    if done == 0:
        fail(f"DBC {path}: no message could be round-tripped (skipped: {skipped})")
    print(f"DBC: {done} messages encoded, echoed and decoded; skipped {len(skipped)} {skipped}")


class _QuietSplitFrames(logging.Filter):
    """python-can warns whenever a TCP read ends mid-element, which is normal under load."""

    def filter(self, record):
        return "incomplete message" not in record.getMessage()


def main():
    logging.getLogger("can.interfaces.socketcand.socketcand").addFilter(_QuietSplitFrames())
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=29536)
    ap.add_argument("--channel", default="vcan0")
    ap.add_argument("--dbc", default=None, help="DBC to round-trip (skipped if empty/missing)")
    ap.add_argument("--burst", type=int, default=500)
    args = ap.parse_args()

    bus = can.Bus(interface="socketcand", host=args.host, port=args.port, channel=args.channel)
    try:
        frames = [
            can.Message(arbitration_id=0x123, is_extended_id=False, data=[0xDE, 0xAD, 0xBE, 0xEF]),
            can.Message(arbitration_id=0x7FF, is_extended_id=False, data=[]),
            can.Message(arbitration_id=0x001, is_extended_id=False, data=[0x0A]),
            can.Message(arbitration_id=0x1ABCDEF, is_extended_id=True, data=list(range(8))),
            can.Message(arbitration_id=0x5, is_extended_id=True, data=[0xFF, 0x00, 0x0F]),
        ]
        for f in frames:
            bus.send(f)
            recv_expect(bus, f)
        print(f"single frames: {len(frames)} echoed")

        t0 = time.monotonic()
        for i in range(args.burst):
            bus.send(can.Message(arbitration_id=0x200, is_extended_id=False,
                                 data=i.to_bytes(2, "little")))
        for i in range(args.burst):
            recv_expect(bus, can.Message(arbitration_id=0x200, is_extended_id=False,
                                         data=i.to_bytes(2, "little")), timeout=5.0)
        dt = time.monotonic() - t0
        print(f"burst: {args.burst} frames echoed in order, {args.burst / dt:.0f} frames/s")

        if args.dbc and os.path.isfile(args.dbc) and os.path.getsize(args.dbc) > 0:
            check_dbc(bus, args.dbc)
        else:
            print(f"DBC: skipped ({args.dbc or 'no --dbc'} missing or empty)")
    finally:
        bus.shutdown()
    print("OK python-can socketcand check passed")


if __name__ == "__main__":
    main()
