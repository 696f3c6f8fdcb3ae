"""Decodes a candump -L log (rig export / rig up --record's can.log) with the rig's DBC via
cantools, and prints per-message frame counts and the sums of SteeringState.EncoderCount
and SteeringState.Torque, for the Rust test to compare with its own decoding.

usage: candump_decode.py LOG DBC
"""
import sys

import cantools
from cantools.logreader import Parser

log, dbc = sys.argv[1], sys.argv[2]
db = cantools.database.load_file(dbc)
counts = {}
enc_sum = 0
torque_sum = 0.0
frames = 0
with open(log) as f:
    for entry in Parser(f):
        frames += 1
        msg = db.get_message_by_frame_id(entry.frame_id)
        decoded = msg.decode(entry.data, decode_choices=False)
        counts[msg.name] = counts.get(msg.name, 0) + 1
        if msg.name == "SteeringState":
            enc_sum += int(decoded["EncoderCount"])
            torque_sum += float(decoded["Torque"])
for name in sorted(counts):
    print(f"count {name} {counts[name]}")
print(f"frames {frames}")
print(f"encoder_sum {enc_sum}")
print(f"torque_sum {torque_sum:.9f}")
print("candump_decode: OK")
