# Joins a cellvisor-canhub bus with python-can's socketcand interface and reports which kinds
# of CANopen traffic of one node it saw: boot-up or heartbeat, SDO response, TPDO1. (Debian's
# python-can 4.1 may drop a frame at a TCP read boundary, so no single frame is required.)
import sys
import time

import can

host, port, channel, node = sys.argv[1], int(sys.argv[2]), sys.argv[3], int(sys.argv[4])
bus = can.Bus(interface="socketcand", host=host, port=port, channel=channel)
print("ready", flush=True)
wanted = {0x700 + node: "heartbeat", 0x580 + node: "sdo-response", 0x180 + node: "tpdo1"}
seen = set()
deadline = time.monotonic() + 20
while time.monotonic() < deadline and len(seen) < len(wanted):
    msg = bus.recv(timeout=0.5)
    if msg is None:
        continue
    name = wanted.get(msg.arbitration_id)
    if name:
        seen.add(name)
print("seen " + " ".join(sorted(seen)), flush=True)
bus.shutdown()
