import sys, time, struct
from pymavlink import mavutil
url, out, dur = sys.argv[1], sys.argv[2], float(sys.argv[3])
m = mavutil.mavlink_connection(url, source_system=255, source_component=190)
f = open(out, "wb")
t_end = time.monotonic() + dur
last = 0
while time.monotonic() < t_end:
    if time.monotonic() - last > 1:
        m.mav.heartbeat_send(6, 8, 0, 0, 0); last = time.monotonic()
    msg = m.recv_match(blocking=True, timeout=0.2)
    if msg is not None and msg.get_type() != "BAD_DATA":
        f.write(struct.pack(">Q", int(time.time() * 1e6) & ~3) + msg.get_msgbuf())
f.close()
