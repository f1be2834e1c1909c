"""--forward: a ground station on a loopback socket watches a lockstep flight (HEARTBEAT, ATTITUDE), reads a
parameter through it, and its setpoint, arming and stream-rate messages are dropped: the flight completes."""

from __future__ import annotations

import json
import socket
import threading

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from flightctl.cli import main


class _Buf:
    def __init__(self):
        self.data = b""

    def write(self, b):
        self.data += bytes(b)


class GroundStation(threading.Thread):
    """Receives whatever the companion forwards; on the first datagram, answers with a HEARTBEAT, a parameter
    read and three messages the forwarder must drop."""

    def __init__(self) -> None:
        super().__init__(name="gcs", daemon=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.stop = threading.Event()
        self.rx = mavlink.MAVLink(None, 255, 190)
        self.rx.robust_parsing = True
        self.counts: dict = {}
        self.param_values: list = []
        self.sent = False

    def _requests(self) -> bytes:
        buf = _Buf()
        m = mavlink.MAVLink(buf, 255, 190)
        m.heartbeat_send(6, 8, 0, 0, 4)
        m.param_request_read_send(1, 1, b"COM_DISARM_LAND", -1)   # one the companion never reads
        m.command_long_send(1, 1, 511, 0, 30, -1, 0, 0, 0, 0, 0)          # stop ATTITUDE: would starve the estimator
        m.set_attitude_target_send(0, 1, 1, 0, [1, 0, 0, 0], 0, 0, 0, 0.0)  # zero thrust: would fight the companion
        m.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)            # arm
        return buf.data

    def run(self) -> None:
        while not self.stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65535)
            except socket.timeout:
                continue
            except OSError:
                return
            for msg in self.rx.parse_buffer(data) or []:
                if msg.get_srcSystem() == 1:
                    name = msg.get_type()
                    self.counts[name] = self.counts.get(name, 0) + 1
                    if name == "PARAM_VALUE":
                        self.param_values.append(msg.param_id)
            if not self.sent:
                self.sock.sendto(self._requests(), addr)
                self.sent = True


def test_a_ground_station_watches_a_lockstep_flight_through_forward(tmp_path):
    gcs = GroundStation()
    gcs.start()
    try:
        rec = tmp_path / "rec"
        rc = main(["--in-process", "--profile", "short", "--seed", "3", "--forward", f"udpout:127.0.0.1:{gcs.port}",
                   "--record", str(rec), "--json", str(rec / "summary.json")])
    finally:
        gcs.stop.set()
        gcs.join(5.0)
        gcs.sock.close()
    summary = json.loads((rec / "summary.json").read_text())
    assert rc == 0 and summary["completed"], summary["message"]
    assert gcs.counts.get("HEARTBEAT", 0) >= 10                 # 1 Hz over the >10 s simulated flight
    assert gcs.counts.get("ATTITUDE", 0) > 1000                 # 100 Hz on the onboard link
    assert "COM_DISARM_LAND" in gcs.param_values                # the reply to the station's own request
    fwd = summary["link"]["forward"]
    assert fwd["blocked"] == {"command 511": 1, "SET_ATTITUDE_TARGET": 1, "arming": 1}
    assert fwd["from_gcs_frames"] == 2 and fwd["to_gcs_dropped"] == 0


def test_a_dry_run_forwards_to_the_station_and_sends_nothing_to_the_autopilot(tmp_path):
    gcs = GroundStation()
    gcs.start()
    try:
        rc = main(["--realtime", "--dry-run", "--dry-run-duration", "3", "--no-record", "--seed", "3",
                   "--forward", f"udpout:127.0.0.1:{gcs.port}", "--json", str(tmp_path / "s.json")])
    finally:
        gcs.stop.set()
        gcs.join(5.0)
        gcs.sock.close()
    summary = json.loads((tmp_path / "s.json").read_text())
    assert rc == 0 and summary["message"] == "dry run: nothing was sent"
    assert gcs.counts.get("ATTITUDE", 0) > 100                  # the station watches the dry run
    fwd = summary["link"]["forward"]
    assert fwd["blocked"].get("dry run", 0) >= 1                 # its HEARTBEAT and parameter read: not sent
    assert "COM_DISARM_LAND" not in gcs.param_values            # so the autopilot never answered the read
