"""Damage in a recording is reported as damage (a warning, exit 0), never as a regression (exit 1),
and never makes a replay run away: a flipped bit in a message id, a record whose time jumps ahead."""

from __future__ import annotations

import shutil
import struct
from pathlib import Path

from flightctl.cli import main
from flightctl.io.tlog import scan_tlog

GOLDEN = Path(__file__).resolve().parents[1] / "data" / "golden" / "nominal"


def _copy(tmp_path: Path) -> tuple:
    d = tmp_path / "rec"
    d.mkdir()
    shutil.copy(GOLDEN / "flight.meta.json", d / "flight.meta.json")
    data = bytearray((GOLDEN / "flight.tlog").read_bytes())
    return d / "flight.tlog", data, scan_tlog(bytes(data)).records


def test_f9_a_flipped_bit_in_a_setpoints_message_id_is_damage_exit_0(tmp_path, capsys):
    path, data, records = _copy(tmp_path)
    r = [r for r in records if r.msgid == 82 and r.sysid == 245][10]
    assert data[r.offset + 8] == 0xFD
    data[r.offset + 8 + 8] |= 0x40                  # message id 82 -> 16466 (bit 14)
    path.write_bytes(bytes(data))
    rc = main(["replay", str(path), "--quiet", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert f"record at byte {r.offset}: message id 16466 is in no known MAVLink dialect" in err
    assert "does not reproduce" not in err and "departs from the recorded setpoints" in err
    assert rc == 0


def test_a_record_whose_time_jumps_12_h_ahead_is_dropped_and_the_replay_stays_bounded(tmp_path, capsys):
    path, data, records = _copy(tmp_path)
    r = records[len(records) // 2]
    (t,) = struct.unpack_from(">Q", data, r.offset)
    struct.pack_into(">Q", data, r.offset, t + 12 * 3600 * 1_000_000)     # still "within a day": scanned
    path.write_bytes(bytes(data))
    rc = main(["replay", str(path), "--quiet", "--out", str(tmp_path / "out"), "--json", str(tmp_path / "s.json")])
    err = capsys.readouterr().err
    assert f"1 record(s) isolated by a time jump (damage), dropped: at byte {r.offset}" in err
    assert rc == 0
    import json

    s = json.loads((tmp_path / "s.json").read_text())
    # the jumped record (a received one) no longer moves the replay clock 12 h ahead: without the fix every
    # timeout fired there and the mission was "not finished within 60 s"
    assert s["completed"] is True and s["ticks"] < 4000


# ------------------------------------------------------------------- divergence of the estimate
SITL_GCS = Path(__file__).resolve().parents[1] / "data" / "logs" / "sitl" / "bundled_sitl_px4_gcs_link_2hz_imu.tlog"


def test_dry_run_of_a_ground_station_tlog_of_the_bundled_sitl_does_not_diverge(tmp_path, capsys):
    """The .tlog a ground station recorded from `python -m sitl` (the GCS link: 2 Hz HIGHRES_IMU, 1 Hz
    ALTITUDE) while flightctl flew the mission on the other link. The model-based filter was told hover
    thrust in a dry run: its altitude ran away as a parabola (to 21 m; 139 m in a longer flight) with
    gate-reset teeth, and nothing said so. Told the thrust the accelerometer measures, it follows."""
    rc = main(["replay", str(SITL_GCS), "--quiet", "--compare", "--out", str(tmp_path / "o"),
               "--json", str(tmp_path / "s.json")])
    out = capsys.readouterr().out
    import json

    c = json.loads((tmp_path / "s.json").read_text())["compare"]
    assert "FAULT" not in out and c["estimator_faults"] == 0
    assert c["alt_m"]["rms"] < 0.5 and c["alt_m"]["max"] < 2.5
    assert rc == 0


def test_a_diverging_altitude_is_a_fault_with_exit_1(tmp_path, capsys, monkeypatch):
    """The same replay with the filter told hover thrust (the behaviour before the fix): the divergence is
    detected on the altitude axis, named with its time, and the replay exits 1."""
    import flightctl.replay.run as run

    monkeypatch.setattr(run, "_with_thrust_tap", lambda cls: cls)
    rc = main(["replay", str(SITL_GCS), "--quiet", "--out", str(tmp_path / "o")])
    o = capsys.readouterr()
    assert "FAULT: estimate diverges from the autopilot's at t=" in o.out and "altitude differs by more than" in o.out
    assert rc == 1


def test_divergence_is_detected_on_every_axis_and_a_never_converged_estimate_too():
    import numpy as np

    from flightctl.replay.compare import compare, never_converged_fault

    t = np.arange(0, 20_000_000, 10_000, dtype=np.int64)            # 20 s at 100 Hz
    ref = np.zeros((len(t), 3))
    for axis, k in (("roll", 0), ("pitch", 1), ("yaw", 2)):
        est = ref.copy()
        est[t > 5_000_000, k] = np.radians(60.0)                      # 60 deg off from 5 s on
        c = compare({"t_us": t, "euler_rad": est, "alt_m": np.zeros(len(t))},
                    {"att_t_us": t, "att_euler_rad": ref, "alt_t_us": t, "alt_m": np.zeros(len(t))})
        assert [(f["kind"], f["axis"]) for f in c["faults"] if f["ours"]] == [("estimate diverges", axis)]
        assert c["estimator_faults"] == 1 and c["after_fault"] is not None
    alt = 0.05 * ((t - 5_000_000).clip(0) * 1e-6) ** 2                # a parabola, 11 m at 20 s
    c = compare({"t_us": t, "euler_rad": ref, "alt_m": alt},
                {"att_t_us": t, "att_euler_rad": ref, "alt_t_us": t, "alt_m": np.zeros(len(t))})
    (f,) = c["faults"]
    assert f["axis"] == "altitude" and 12.0 < f["t_us"] * 1e-6 < 13.0    # 3 m at 12.7 s
    c = compare({"t_us": t, "euler_rad": ref, "alt_m": np.zeros(len(t))},
                {"att_t_us": t, "att_euler_rad": ref, "alt_t_us": t, "alt_m": np.zeros(len(t))},
                extra_faults=[never_converged_fault(0, 20.0)])
    assert [f["kind"] for f in c["faults"]] == ["estimate never converged"] and c["estimator_faults"] == 1


def test_an_estimate_that_fails_on_a_damaged_log_is_a_warning_exit_0(tmp_path, capsys, monkeypatch):
    """docs/replay.md: damage is a warning and exit 0, whatever it then does to the estimate."""
    import flightctl.replay.run as run

    monkeypatch.setattr(run, "_with_thrust_tap", lambda cls: cls)          # an estimate that diverges
    data = SITL_GCS.read_bytes()
    p = tmp_path / "damaged.tlog"
    p.write_bytes(data[:5000] + b"\x55" * 37 + data[5000:])                 # and garbage inside
    rc = main(["replay", str(p), "--quiet", "--out", str(tmp_path / "o")])
    o = capsys.readouterr()
    assert "unreadable: skipped, resynchronised" in o.err
    assert "FAULT: estimate diverges" in o.out and "which is damaged" in o.err
    assert rc == 0


def test_a_non_finite_estimate_is_a_divergence_too():
    import numpy as np

    from flightctl.replay.compare import compare

    t = np.arange(0, 10_000_000, 10_000, dtype=np.int64)
    ref = np.zeros((len(t), 3))
    est = ref.copy()
    est[t > 4_000_000] = np.nan
    alt = np.where(t > 4_000_000, np.nan, 0.0)
    c = compare({"t_us": t, "euler_rad": est, "alt_m": alt},
                {"att_t_us": t, "att_euler_rad": ref, "alt_t_us": t, "alt_m": np.zeros(len(t))})
    assert {f["axis"] for f in c["faults"]} == {"roll", "pitch", "yaw", "altitude"}
