"""Flights under faults (issue 17's standing campaign, bounded and seeded for CI): the companion against the
bundled SITL, both personalities, on the virtual clock of :mod:`tests.campaign.harness` (a real-time flight,
paced SITL and the companion on its wall clock, that is deterministic and runs faster than real time).

Faults: autopilot freezes of 0.1-5 s (the SITL stopped and continued, its clock paused or jumping), telemetry
blackouts up to 5 s, one-way latency up to 200 ms, datagram loss up to 60 % each way, and the companion killed
(kill -9) at take-off, mid-mission and landing. Each flight must end **completed**, or in a **landing failsafe**
(landed and disarmed, the reason given), never crashed; a killed companion leaves the vehicle landed or level
and holding; a link already slower than the failsafe's link-delay bound before arming is refused (nothing arms:
:data:`LATENCY_CASES`). The figures are in docs/reliability.md ("Flights under faults"); reproduce them with
``python -m tests.campaign.test_flight_faults`` (prints one line per flight).
"""

from __future__ import annotations

import pytest

from tests.campaign.harness import fly

AUTOPILOTS = ("px4", "ardupilot")

#: (name, fly() keywords): the scenarios, each flown on both personalities with seed 1 (the CI set)
SCENARIOS = [
    ("freeze 0.1 s", dict(freeze=(6.0, 0.1))),
    ("freeze 0.4 s", dict(freeze=(6.0, 0.4))),
    ("freeze 1 s", dict(freeze=(6.0, 1.0))),
    ("freeze 5 s", dict(freeze=(6.0, 5.0))),
    # (flown on after the companion ends: PX4's own offboard-loss failsafe may take over, below)
    ("freeze 0.4 s, clock jumps", dict(freeze=(6.0, 0.4), freeze_clock="jump", after_s=15.0)),
    ("freeze 5 s, clock jumps", dict(freeze=(6.0, 5.0), freeze_clock="jump", after_s=15.0)),
    ("blackout 1.5 s", dict(overrides=["sitl.faults.blackout_start_s=8", "sitl.faults.blackout_duration_s=1.5"])),
    ("blackout 5 s", dict(overrides=["sitl.faults.blackout_start_s=8", "sitl.faults.blackout_duration_s=5"])),
    ("loss 20 %", dict(overrides=["sitl.faults.uplink_loss=0.2", "sitl.faults.downlink_loss=0.2"])),
    ("loss 60 %", dict(overrides=["sitl.faults.uplink_loss=0.6", "sitl.faults.downlink_loss=0.6"])),
    ("kill at take-off", dict(kill_s=0.7)),
    ("kill mid-mission", dict(kill_s=6.0)),
    ("kill landing", dict(kill_s=13.0)),
]


def outcome(r) -> tuple:
    """(kind, detail) of a flight: 'completed', 'landing failsafe', "autopilot's failsafe: landed" (handed back
    to the autopilot's own failsafe, which landed and disarmed), 'killed: landed', 'killed: holds level',
    'killed: still on the ground' (killed before it lifted off),
    'refused before arming' (a pre-flight step never got through, the vehicle never armed), or 'FAILED'
    (crashed, still armed after a failsafe, ended otherwise)."""
    t, s = r.truth, r.summary
    if t.crashes:
        return "FAILED", f"crashed ({t.crashes})"
    if s is None:                                 # the companion was killed
        if not t.final_armed and t.final_alt_m < 0.05:
            return "killed: landed", t.final_mode
        if t.final_armed and t.final_alt_m < 0.05 and t.max_alt_m < 0.05:
            return "killed: still on the ground", f"{t.final_mode}, armed"    # (killed before lifting off)
        if t.final_armed and t.final_tilt_deg < 5.0 and t.max_tilt_after_kill_deg < 45.0:
            return "killed: holds level", f"{t.final_mode} at {t.final_alt_m:.1f} m"
        return "FAILED", f"killed: armed={t.final_armed} alt={t.final_alt_m:.2f} tilt={t.final_tilt_deg:.0f}"
    if s.completed and not s.crashed:
        return "completed", s.message
    if s.failsafe and not s.crashed and not t.final_armed and "landed and disarmed" in s.message:
        return "landing failsafe", s.failsafe
    if (s.failsafe and s.message.startswith("handed back") and not t.crashes and not t.final_armed
            and t.final_alt_m < 0.05):
        # an autopilot whose clock jumped over a freeze saw no setpoint for longer than its offboard-loss
        # timeout (PX4's COM_OF_LOSS_T, 0.3 s) and ran its own failsafe, which landed the vehicle
        return "autopilot's failsafe: landed", f"{s.failsafe}, then {t.final_mode}"
    if not t.armed_seen and r.exit_code == 1:
        return "refused before arming", s.message     # (never took off: safe, but not a flight)
    return "FAILED", f"exit {r.exit_code}: {s.message}"


#: (scenario, autopilot) that fail today, each with its reason; strict, so the fix flips them
KNOWN: dict = {
}


#: one-way latency (+ jitter up to a tenth of it) each way: (name, fly() keywords, the outcome it must have). Up to
#: the failsafe's link-delay bound (0.060 s measured: half the quicker of the last two TIMESYNC round trips)
#: the companion flies the mission; a link already slower than that before arming is refused (one line, exit 1,
#: nothing armed); a link that slows down past it in flight (the onset 6 s after arming) lands in the autopilot's
#: own land mode, whose loops have no link in them. Before the bound, 100 ms from the start crashed PX4 seeds 1
#: and 3 and ArduPilot seed 3 (the estimate ran away first). docs/reliability.md, flights under faults (latency)
LATENCY_CASES = [
    ("50 ms", dict(overrides=["sitl.faults.latency_s=0.05", "sitl.faults.jitter_s=0.005"]), "completed"),
    ("100 ms", dict(overrides=["sitl.faults.latency_s=0.1", "sitl.faults.jitter_s=0.01"]), "refused before arming"),
    ("150 ms", dict(overrides=["sitl.faults.latency_s=0.15", "sitl.faults.jitter_s=0.015"]), "refused before arming"),
    ("200 ms", dict(overrides=["sitl.faults.latency_s=0.2", "sitl.faults.jitter_s=0.02"]), "refused before arming"),
    # (1 s after arming: ArduPilot still spools up on the pad, and once waited there for its timeout, 15 s, then
    # ended "did not leave ON_GROUND" though the failsafe had landed it)
    ("200 ms from 1 s", dict(latency_onset=(1.0, 0.2, 0.02)), "landing failsafe"),
    ("100 ms from 6 s", dict(latency_onset=(6.0, 0.1, 0.01)), "landing failsafe"),
    ("150 ms from 6 s", dict(latency_onset=(6.0, 0.15, 0.015)), "landing failsafe"),
    ("200 ms from 6 s", dict(latency_onset=(6.0, 0.2, 0.02)), "landing failsafe"),
]


def check_latency_outcome(r, expected: str) -> str:
    """The assertion of a latency case (:data:`LATENCY_CASES`) on a flight ``r``; returns its detail line."""
    kind, detail = outcome(r)
    assert r.truth.crashes == 0, f"crashed: {r.truth}"
    assert kind == expected, f"{kind}: {detail}; truth {r.truth}"
    if expected == "refused before arming":
        assert detail.startswith("refusing to arm: link too slow: one-way delay"), detail
        assert not r.truth.armed_seen and r.truth.max_alt_m < 0.05 and r.exit_code == 1
    elif expected == "landing failsafe":
        # the link-delay row, not a later one (the runaway estimate's): the autopilot's land mode flew it down
        assert detail.startswith("link too slow: one-way delay"), detail
        assert r.truth.max_tilt_deg < 60.0, r.truth
    else:
        assert r.summary.failsafe is None and r.truth.max_tilt_deg < 45.0, (r.summary.failsafe, r.truth)
    return detail


@pytest.mark.parametrize("autopilot", AUTOPILOTS)
@pytest.mark.parametrize("name,kw,expected", LATENCY_CASES, ids=[c[0] for c in LATENCY_CASES])
def test_latency_flies_within_the_bound_and_lands_or_refuses_beyond_it(autopilot, name, kw, expected):
    r = fly(autopilot=autopilot, seed=1, profile=None, **kw)
    check_latency_outcome(r, expected)


def _cases():
    for autopilot in AUTOPILOTS:
        for name, kw in SCENARIOS:
            reason = KNOWN.get((name, autopilot))
            marks = [pytest.mark.xfail(strict=True, reason=reason)] if reason else []
            yield pytest.param(autopilot, name, kw, marks=marks, id=f"{name}-{autopilot}")


@pytest.mark.parametrize("autopilot,name,kw", list(_cases()))
def test_flight_under_fault_ends_completed_or_in_a_landing_failsafe(autopilot, name, kw):
    r = fly(autopilot=autopilot, seed=1, profile=None, **kw)
    kind, detail = outcome(r)
    assert kind not in ("FAILED", "refused before arming"), f"{autopilot} {name}: {detail}; truth {r.truth}"
    assert r.truth.max_tilt_deg < 90.0


#: kill -9 of the companion flying PX4 with rate setpoints, the bundled PX4 on its measured rate model (PX4 flies
#: the last rate setpoint until COM_OF_LOSS_T): take-off climb, steps, hover, landing [s after arming]
PX4_RATE_MODEL_KILLS = (("take-off", 2.5), ("steps", 4.0), ("hover", 9.0), ("landing", 13.0))


@pytest.mark.parametrize("phase,kill_s", PX4_RATE_MODEL_KILLS, ids=[p for p, _ in PX4_RATE_MODEL_KILLS])
def test_px4_companion_killed_with_rates_output_lands_or_holds_level_on_the_px4_rate_model(phase, kill_s):
    """Before the companion set COM_OF_LOSS_T (0.3 s, read back) and limited the rate setpoints to 45 deg per
    COM_OF_LOSS_T, PX4 held the last rate for the default 1 s: killed at 2.5-13 s, seeds 1-3, 13 of 15 crashed
    and one more tipped past 80 deg. Now it must land or hold level, and never tip past 45 deg."""
    r = fly(autopilot="px4", seed=1, profile=None, kill_s=kill_s, overrides=["sitl.px4.rate_model=px4"])
    kind, detail = outcome(r)
    assert kind in ("killed: landed", "killed: holds level"), f"{phase}: {kind}: {detail}; truth {r.truth}"
    assert r.truth.crashes == 0 and r.truth.max_tilt_after_kill_deg < 45.0, r.truth
    assert abs(r.link.vehicle.params["of_loss_timeout_s"] - 0.3) < 1e-6


def main(seeds=(1, 2, 3)) -> None:
    """Fly every scenario on both personalities for each seed; print one line per flight and the tally."""
    import collections
    import time

    tally = collections.Counter()
    for autopilot in AUTOPILOTS:
        for name, kw in SCENARIOS:
            for seed in seeds:
                t0 = time.perf_counter()
                try:
                    r = fly(autopilot=autopilot, seed=seed, profile=None, **kw)
                except Exception as exc:          # (the SITL or the companion died: a failure, not the end)
                    tally["FAILED"] += 1
                    print(f"{autopilot:9s} {name:28s} seed {seed}: FAILED {type(exc).__name__}: {exc}", flush=True)
                    continue
                kind, detail = outcome(r)
                tally[kind] += 1
                print(f"{autopilot:9s} {name:28s} seed {seed}: {kind:20s} {detail} "
                      f"(peak tilt {r.truth.max_tilt_deg:.0f} deg, {time.perf_counter() - t0:.1f} s)", flush=True)
    latency_cases(seeds, tally)
    for phase, kill_s in PX4_RATE_MODEL_KILLS:
        for seed in seeds:
            r = fly(autopilot="px4", seed=seed, profile=None, kill_s=kill_s, overrides=["sitl.px4.rate_model=px4"])
            kind, detail = outcome(r)
            tally[kind] += 1
            print(f"px4       kill at {phase:10s} (PX4 rate model) seed {seed}: {kind:20s} {detail} "
                  f"(peak tilt after the kill {r.truth.max_tilt_after_kill_deg:.0f} deg)", flush=True)
    print(dict(tally))


def latency_cases(seeds=(1, 2, 3), tally=None) -> None:
    """Fly :data:`LATENCY_CASES` on both personalities for each seed; one line per flight (FAILED: not the
    outcome the case must have), and the tally when none is given."""
    import collections

    own = tally is None
    tally = collections.Counter() if own else tally
    for autopilot in AUTOPILOTS:
        for name, kw, expected in LATENCY_CASES:
            for seed in seeds:
                r = fly(autopilot=autopilot, seed=seed, profile=None, **kw)
                kind, detail = outcome(r)
                try:
                    check_latency_outcome(r, expected)
                except AssertionError as exc:
                    kind, detail = "FAILED", f"expected {expected}: {exc}"
                tally[kind] += 1
                print(f"{autopilot:9s} latency {name:16s} seed {seed}: {kind:20s} {detail[:80]} "
                      f"(peak tilt {r.truth.max_tilt_deg:.0f} deg)", flush=True)
    if own:
        print(dict(tally))


def latency_bound(seeds=(1, 2, 3), latencies_s=(0.05, 0.055, 0.06, 0.075, 0.1)) -> None:
    """Where the link-delay bound comes from: each latency (+ a tenth of it as jitter) from the start, with the
    bound lifted (``max_link_delay_s`` 1 s), on both personalities; one line per flight with the measured delay
    (half the quickest TIMESYNC round trip) and what the loop did."""
    from flightctl.safety.failsafe import FailsafeConfig

    lifted = dict(failsafe=FailsafeConfig(max_link_delay_s=1.0))
    for autopilot in AUTOPILOTS:
        for lat in latencies_s:
            for seed in seeds:
                r = fly(autopilot=autopilot, seed=seed, profile=None, opts_kw=lifted,
                        overrides=[f"sitl.faults.latency_s={lat}", f"sitl.faults.jitter_s={lat / 10}"])
                kind, detail = outcome(r)
                rtt = (r.summary.link.get("timesync") or {}).get("rtt_ms_p50") if r.summary is not None else None
                measured = f"{rtt / 2:.1f} ms" if rtt is not None else "?"
                print(f"{autopilot:9s} {lat * 1e3:4.0f} ms (measured {measured}) seed {seed}: {kind:18s} "
                      f"{detail[:90]} (peak tilt {r.truth.max_tilt_deg:.0f} deg)", flush=True)


if __name__ == "__main__":
    import sys

    # (no argument: every case; 'latency': the latency cases; 'latency-bound': where the bound comes from)
    {"latency": latency_cases, "latency-bound": latency_bound}.get(" ".join(sys.argv[1:]), main)()
