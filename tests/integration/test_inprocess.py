"""One core, two transports: the companion against the bundled SITL in its own process (memory link, no
sockets) and over UDP on 127.0.0.1 in lockstep exchange the same bytes, so every setpoint is identical
(issue 4's lockstep equivalence; docs/architecture.md "one core, four ways to run it")."""

from __future__ import annotations

import json

import pytest

from flightctl.cli import main
from flightctl.io.tlog import scan_tlog

SENDER = 245          # the companion's system id: its records are the setpoints and commands it sent


def _fly(tmp_path, name, *args):
    rec = tmp_path / name
    rc = main([*args, "--record", str(rec), "--json", str(rec / "summary.json")])
    records = scan_tlog((rec / "flight.tlog").read_bytes()).records
    packets = [bytes(r.packet) for r in records]
    return rc, json.loads((rec / "summary.json").read_text()), packets, (rec / "flight.csv").read_text()


def _sent(packets):
    """Packets sent by the companion (MAVLink 2 header: system id at byte 5)."""
    return [p for p in packets if p[0] == 0xFD and p[5] == SENDER]


@pytest.mark.parametrize("autopilot,output", [("px4", "actuator"), ("ardupilot", "attitude")])
def test_in_process_and_udp_lockstep_send_identical_setpoints(tmp_path, autopilot, output):
    common = ("--autopilot", autopilot, "--output", output, "--profile", "short", "--seed", "4")
    rc_m, s_m, pk_m, table_m = _fly(tmp_path, "memory", "--in-process", *common)
    rc_u, s_u, pk_u, table_u = _fly(tmp_path, "udp", *common)
    assert rc_m == rc_u == 0, (s_m["message"], s_u["message"])
    sent_m, sent_u = _sent(pk_m), _sent(pk_u)
    assert len(sent_m) > 500                       # the whole short mission's setpoints, not a handful
    assert sent_m == sent_u                        # every byte of every setpoint and command
    assert pk_m == pk_u                            # and of the telemetry the companion received
    assert table_m == table_u                      # estimates, references and U1..U4 per tick
    for key in ("settle_5pct_s", "rms_ss_m", "tv_rate", "setpoints_sent", "failsafe"):
        assert s_m[key] == s_u[key], key


def test_in_process_rejects_realtime_and_connect(capsys):
    assert main(["--in-process", "--realtime"]) == 2
    assert main(["--in-process", "--connect", "udpin:127.0.0.1:14540"]) == 2
    assert "--in-process" in capsys.readouterr().err
