"""An independent CAN peer: python-can's socketcand interface on a cellvisor-canhub bus.

    python_can_peer.py HOST PORT BUS EXPECT

Prints "ready" once connected, then "rx ID DATA" (hex) for each of the EXPECT frames it
receives, sends 181#01020304 and 1ABCDEF0#CAFE, prints "sent" and exits."""
import sys
import time

import can

host, port, channel, expect = sys.argv[1], int(sys.argv[2]), sys.argv[3], int(sys.argv[4])
bus = can.Bus(interface="socketcand", host=host, port=port, channel=channel)
print("ready", flush=True)
got = 0
deadline = time.monotonic() + 10
while got < expect and time.monotonic() < deadline:
    msg = bus.recv(timeout=0.5)
    if msg is None:
        continue
    print("rx %X %s" % (msg.arbitration_id, bytes(msg.data).hex().upper()), flush=True)
    got += 1
bus.send(can.Message(arbitration_id=0x181, data=[1, 2, 3, 4], is_extended_id=False))
time.sleep(0.05)
bus.send(can.Message(arbitration_id=0x1ABCDEF0, data=[0xCA, 0xFE], is_extended_id=True))
print("sent", flush=True)
time.sleep(0.3)
bus.shutdown()
sys.exit(0 if got == expect else 1)
