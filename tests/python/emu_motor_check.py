#!/usr/bin/env python3
"""python-can + cantools against the emulated rig over socketcand.

Connects to a socketcand server that exposes the virtual bus with the emulated nodes,
decodes SteeringState frames with the rig's DBC, sends a MotorCommand that the emulated
motor node accepts, and one with a bad CRC that it rejects. Exit 0 on success.

usage: emu_motor_check.py HOST PORT CHANNEL DBC
"""
import sys
import threading
import time

import can
import cantools

STEERING_STATE = 0x183
MOTOR_STATE = 0x182
MOTOR_COMMAND = 0x202


def crc8_j1850(data):
    crc = 0xFF
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def e2e_ok(can_id, payload):
    return crc8_j1850(bytes([can_id & 0xFF, can_id >> 8]) + bytes(payload[1:])) == payload[0]


def fail(msg):
    print(f"emu_motor_check: FAIL: {msg}")
    sys.exit(1)


HEARTBEAT_HOST = 0x701
HEARTBEAT_MOTOR = 0x702
OPERATIONAL = 5


class Host:
    """This script is the host: like real host firmware written to docs/can-protocol.md it
    sends Heartbeat_Host (0x701, Operational) every 100 ms, without which the motor node
    stays PreOperational (bridge off). One lock for every send: the heartbeat thread and
    the main thread share the socketcand connection."""

    def __init__(self, bus, db):
        self.bus, self.db = bus, db
        self.lock = threading.Lock()
        self.stop = threading.Event()
        self.t0 = time.monotonic()
        self.thread = threading.Thread(target=self._beat, daemon=True)

    def send(self, msg):
        with self.lock:
            self.bus.send(msg)

    def _beat(self):
        while not self.stop.is_set():
            uptime = int((time.monotonic() - self.t0) * 1000) & 0xFFFFFFFF
            data = self.db.encode_message("Heartbeat_Host", {"State": OPERATIONAL, "Uptime": uptime, "ErrorCount": 0})
            self.send(can.Message(arbitration_id=HEARTBEAT_HOST, data=data, is_extended_id=False))
            self.stop.wait(0.1)


def main():
    host, port, channel, dbc_path = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4]
    db = cantools.database.load_file(dbc_path, strict=True)
    bus = can.Bus(interface="socketcand", host=host, port=port, channel=channel)
    h = Host(bus, db)
    h.thread.start()
    try:
        run(bus, db, h)
    finally:
        h.stop.set()
        h.thread.join()
        bus.shutdown()


def motor_command(db, counter, mode, duty, corrupt=False):
    data = bytearray(db.encode_message("MotorCommand", {"Crc": 0, "Counter": counter, "Mode": mode, "Duty": duty}))
    data[0] = crc8_j1850(bytes([MOTOR_COMMAND & 0xFF, MOTOR_COMMAND >> 8]) + bytes(data[1:]))
    if corrupt:
        data[0] ^= 0xFF
    return can.Message(arbitration_id=MOTOR_COMMAND, data=bytes(data), is_extended_id=False)


def wait_motor_state(bus, db, pred, timeout, what):
    seen = []
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = bus.recv(0.2)
        if m is None or m.arbitration_id != MOTOR_STATE:
            continue
        if not e2e_ok(m.arbitration_id, m.data):
            fail(f"MotorState with a bad CRC: {m}")
        s = db.decode_message("MotorState", m.data, decode_choices=False)
        seen.append(s)
        if pred(s):
            return s, seen
    fail(f"timed out waiting for {what}; last MotorState: {seen[-1] if seen else None}")


def run(bus, db, h):
    # 1. Steering state decodes with the DBC and passes the E2E check.
    steering = []
    end = time.monotonic() + 5.0
    while len(steering) < 100 and time.monotonic() < end:
        m = bus.recv(0.5)
        if m is not None and m.arbitration_id == STEERING_STATE:
            if not e2e_ok(m.arbitration_id, m.data):
                fail(f"SteeringState with a bad CRC: {m}")
            steering.append(db.decode_message("SteeringState", m.data, decode_choices=False))
    if len(steering) < 100:
        fail(f"only {len(steering)} SteeringState frames in 5 s")
    for s in steering:
        if not (-65.534 <= s["Torque"] <= 65.534) or not isinstance(s["EncoderCount"], int):
            fail(f"implausible SteeringState {s}")
    counters = [s["Counter"] for s in steering]
    if any(c > 14 for c in counters):
        fail(f"alive counter out of range: {counters}")
    print(f"emu_motor_check: {len(steering)} SteeringState frames decoded, last {steering[-1]}")

    # 2. The motor node goes Operational on the host's heartbeat (docs/can-protocol.md).
    end = time.monotonic() + 5.0
    while True:
        if time.monotonic() > end:
            fail("the motor node's heartbeat never said Operational within 5 s of the host's")
        m = bus.recv(0.5)
        if m is not None and m.arbitration_id == HEARTBEAT_MOTOR:
            if db.decode_message("Heartbeat_Motor", m.data, decode_choices=False)["State"] == OPERATIONAL:
                break
    print("emu_motor_check: the motor node is Operational with the host's heartbeat")

    # 3. A valid command is accepted: the motor node applies the duty.
    h.send(motor_command(db, 0, 1, 0.05))
    s, _ = wait_motor_state(bus, db, lambda s: s["Mode"] == 1 and abs(s["AppliedDuty"] - 0.05) < 1e-3, 2.0,
                            "the accepted command's duty in MotorState")
    print(f"emu_motor_check: command accepted: {s}")
    # Nothing follows it, so the node's watchdog must trip and zero the output.
    s, _ = wait_motor_state(bus, db, lambda s: s["WatchdogTripped"] == 1 and s["AppliedDuty"] == 0, 2.0,
                            "the watchdog trip after the commands stopped")
    print(f"emu_motor_check: watchdog tripped after the commands stopped: {s}")

    # 4. ClearFaults clears the trip.
    h.send(motor_command(db, 1, 3, 0.0))
    wait_motor_state(bus, db, lambda s: s["WatchdogTripped"] == 0 and s["Mode"] == 0, 2.0, "ClearFaults")

    # 5. A command with a bad CRC is rejected: flag set, no output.
    h.send(motor_command(db, 2, 1, 0.5, corrupt=True))
    s, seen = wait_motor_state(bus, db, lambda s: s["CrcErrorSeen"] == 1, 2.0, "CrcErrorSeen after a bad CRC")
    if any(x["AppliedDuty"] != 0 for x in seen):
        fail(f"a command with a bad CRC moved the motor: {seen}")
    print(f"emu_motor_check: bad-CRC command rejected: {s}")
    print("emu_motor_check: OK")


if __name__ == "__main__":
    main()
