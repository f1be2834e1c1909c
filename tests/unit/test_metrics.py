"""Tests of flightctl.metrics (docs/model.md §9) on synthetic RunRecords with known answers."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from flightctl.metrics import (
    NOT_SETTLED,
    TABLE_ROWS,
    compute_metrics,
    format_table,
    hf_fraction,
    overshoot_pct,
    parse_table,
    settling_time_s,
    table_values,
    tv_rate,
    wrap_pi,
)
from flightctl.records import RunRecord

DT = 0.02  # 50 Hz control ticks [s]
N_TICKS = 800  # 16 s run
K_T1 = 500  # index of the tick at t = 10 s (end of the metrics window)


def tick_times(n: int = N_TICKS, dt: float = DT) -> np.ndarray:
    return np.arange(n) * dt


def first_order(t: np.ndarray, tau: float) -> np.ndarray:
    """Unit step response 1 - exp(-t/tau)."""
    return 1.0 - np.exp(-t / tau)


def second_order(t: np.ndarray, zeta: float, wn: float) -> np.ndarray:
    """Unit step response of wn^2/(s^2 + 2 zeta wn s + wn^2), 0 < zeta < 1."""
    wd = wn * math.sqrt(1.0 - zeta**2)
    return 1.0 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1.0 - zeta**2) * np.sin(wd * t))


def second_order_overshoot_pct(zeta: float) -> float:
    return 100.0 * math.exp(-math.pi * zeta / math.sqrt(1.0 - zeta**2))


def make_record(
    t: np.ndarray | None = None,
    north: np.ndarray | None = None,
    east: np.ndarray | None = None,
    alt: np.ndarray | None = None,
    euler: np.ndarray | None = None,
    ref_euler: np.ndarray | None = None,
    u: np.ndarray | None = None,
    rotor_sat: np.ndarray | None = None,
    yaw_desat: np.ndarray | None = None,
    start_ned: tuple[float, float, float] = (0.0, 0.0, 0.0),
    target_ned: tuple[float, float, float] = (1.0, 1.0, -1.0),
    crashed: bool = False,
    name: str = "synthetic",
) -> RunRecord:
    """A RunRecord with the given true north/east/altitude (h = -down) and defaults elsewhere."""
    t = tick_times() if t is None else t
    n = t.size
    tgt = np.asarray(target_ned, dtype=float)
    north = np.full(n, tgt[0]) if north is None else north
    east = np.full(n, tgt[1]) if east is None else east
    alt = np.full(n, -tgt[2]) if alt is None else alt
    pos = np.column_stack([north, east, -alt])
    heading = math.pi / 2
    euler = np.column_stack([np.zeros(n), np.zeros(n), np.full(n, heading)]) if euler is None else euler
    ref_euler = np.column_stack([np.zeros(n), np.zeros(n), np.full(n, heading)]) if ref_euler is None else ref_euler
    u = np.column_stack([np.full(n, 14.715), np.zeros((n, 3))]) if u is None else u
    return RunRecord(
        t_s=t,
        pos_ned_m=pos,
        vel_ned_m_s=np.gradient(pos, t, axis=0),
        euler_rad=euler,
        rates_frd_rad_s=np.zeros((n, 3)),
        ref_pos_ned_m=np.tile(tgt, (n, 1)),
        ref_euler_rad=ref_euler,
        est_pos_ned_m=pos.copy(),
        est_euler_rad=euler.copy(),
        u_cmd=u.copy(),
        u_applied=u,
        rotor_sat=np.zeros((n, 4), dtype=bool) if rotor_sat is None else rotor_sat,
        yaw_desat=np.zeros(n, dtype=bool) if yaw_desat is None else yaw_desat,
        start_ned_m=np.asarray(start_ned, dtype=float),
        target_ned_m=tgt,
        heading_ref_rad=heading,
        control_rate_hz=1.0 / DT,
        crashed=crashed,
        meta={"name": name},
    )


def continuous_settling(f, band: float, t_end: float, y_ref: float = 1.0) -> float:
    """Last time |f(t) - y_ref| > band on a very fine grid (independent of the sampled definition)."""
    tf = np.linspace(0.0, t_end, 2_000_001)
    out = np.abs(f(tf) - y_ref) > band
    return float(tf[np.flatnonzero(out)[-1]]) if out.any() else 0.0


# ----------------------------------------------------------------------------------------------
# settling_time_s
# ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("tau", [0.3, 0.7, 1.5])
@pytest.mark.parametrize("pct", [2.0, 5.0])
def test_settling_first_order_matches_minus_tau_ln_pct(tau: float, pct: float) -> None:
    t = tick_times(K_T1 + 1)
    got = settling_time_s(t, first_order(t, tau), 1.0, pct / 100.0)
    expected = -tau * math.log(pct / 100.0)  # e.g. -tau ln 0.02 for the 2 % band
    assert got is not None
    # first in-band sample after the last out-of-band one: within one tick after the exact time
    assert expected - 1e-9 <= got <= expected + DT + 1e-9


def test_settling_never_out_is_zero_and_out_at_end_is_none() -> None:
    t = tick_times(101)
    assert settling_time_s(t, np.full(101, 1.001), 1.0, 0.02) == 0.0
    y = np.ones(101)
    y[-1] = 1.5
    assert settling_time_s(t, y, 1.0, 0.02) is None


def test_settling_is_time_of_first_sample_after_last_excursion() -> None:
    t = tick_times(101)
    y = np.ones(101)
    y[[10, 37]] = 1.03  # two excursions; the last is at tick 37
    assert settling_time_s(t, y, 1.0, 0.02) == pytest.approx(t[38])
    # measured from the step instant
    assert settling_time_s(t + 5.0, y, 1.0, 0.02, t_step_s=5.0) == pytest.approx(t[38])
    # per-sample reference and NaN treated as out of band
    ref = np.linspace(0.0, 1.0, 101)
    y2 = ref.copy()
    y2[50] = np.nan
    assert settling_time_s(t, y2, ref, 0.02) == pytest.approx(t[51])


# ----------------------------------------------------------------------------------------------
# overshoot_pct
# ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("zeta", [0.3, 0.5, 0.7])
def test_overshoot_second_order_matches_formula(zeta: float) -> None:
    t = tick_times(K_T1 + 1)
    y = second_order(t, zeta, 4.0)
    assert overshoot_pct(y, 0.0, 1.0) == pytest.approx(second_order_overshoot_pct(zeta), abs=0.05)


def test_overshoot_negative_step_offset_start_and_clipping() -> None:
    t = tick_times(K_T1 + 1)
    r = second_order(t, 0.5, 4.0)
    # step from 3 down to 1 (step -2): same relative overshoot
    assert overshoot_pct(3.0 - 2.0 * r, 3.0, 1.0) == pytest.approx(second_order_overshoot_pct(0.5), abs=0.05)
    # an explicit value: min -1.2 for a step 0 -> -1 is 20 %
    assert overshoot_pct(np.array([0.0, -0.5, -1.2, -1.0]), 0.0, -1.0) == pytest.approx(20.0)
    # no overshoot (first order) is clipped to 0, and undershoot does not count as overshoot
    assert overshoot_pct(first_order(t, 0.5), 0.0, 1.0) == 0.0
    assert overshoot_pct(np.array([0.0, -0.3, 0.9]), 0.0, 1.0) == 0.0
    assert overshoot_pct(np.array([0.0, 2.0]), 1.0, 1.0) == 0.0  # zero step


# ----------------------------------------------------------------------------------------------
# tv_rate and hf_fraction
# ----------------------------------------------------------------------------------------------
def test_tv_rate_known_values() -> None:
    t = tick_times(K_T1 + 1)  # [0, 10] s
    toggle = 14.715 + np.where(np.arange(t.size) % 2 == 0, 1.0, -1.0)  # |Δu| = 2 N per tick
    assert tv_rate(t, toggle) == pytest.approx(500 * 2.0 / 10.0)  # 100 N/s
    assert tv_rate(t, 3.0 * t) == pytest.approx(3.0)  # a ramp of 3 N/s
    assert tv_rate(t, 3.0 * t, duration_s=20.0) == pytest.approx(1.5)
    assert tv_rate(t, np.full(t.size, 7.0)) == 0.0


def test_hf_fraction_above_below_mixed_and_constant() -> None:
    t = 6.0 + tick_times(201)  # steady window [6, 10] s at 50 Hz
    high = 0.1 * np.sin(2 * np.pi * 15.0 * t)
    low = 0.1 * np.sin(2 * np.pi * 2.0 * t)
    assert hf_fraction(t, high) > 0.99
    assert hf_fraction(t, low) < 0.01
    assert hf_fraction(t, low + high) == pytest.approx(0.5, abs=0.02)  # equal energy either side
    assert hf_fraction(t, 2.0 + 0.1 * high) > 0.99  # the mean does not count
    assert hf_fraction(t, np.full(t.size, 14.715)) == 0.0
    # tones close to the 10 Hz cutoff fall on the right side of it
    assert hf_fraction(t, np.sin(2 * np.pi * 7.0 * t)) < 0.01
    assert hf_fraction(t, np.sin(2 * np.pi * 13.0 * t)) > 0.99
    # the cutoff is a parameter
    assert hf_fraction(t, low, cutoff_hz=1.0) > 0.99


def test_wrap_pi_interval() -> None:
    a = wrap_pi(np.array([0.0, np.pi, -np.pi, 3 * np.pi, 2 * np.pi - 0.1, -0.1]))
    np.testing.assert_allclose(a, [0.0, np.pi, np.pi, np.pi, -0.1, -0.1], atol=1e-12)


# ----------------------------------------------------------------------------------------------
# compute_metrics
# ----------------------------------------------------------------------------------------------
TAU_N, TAU_A, ZETA_E, WN_E = 0.6, 1.0, 0.5, 4.0


def step_record(crashed: bool = False) -> RunRecord:
    """Known responses on every channel; values after t = 10 s are garbage that the window must drop."""
    t = tick_times()
    k = np.arange(t.size)
    after = k > K_T1
    north = first_order(t, TAU_N)
    east = second_order(t, ZETA_E, WN_E)
    alt = first_order(t, TAU_A)
    for y in (north, east, alt):
        y[after] = 5.0  # would ruin overshoot / RMS if the window were ignored

    u = np.zeros((t.size, 4))
    u[:, 0] = 14.715 + np.where(k % 2 == 0, 1.0, -1.0)  # TV 100 N/s, energy at 25 Hz
    u[:, 1] = 0.1 * np.sin(2 * np.pi * 15.0 * t)  # above 10 Hz
    u[:, 2] = 0.1 * np.sin(2 * np.pi * 2.0 * t)  # below 10 Hz
    u[:, 3] = 0.05
    u[after, 0] = 100.0

    sat = np.zeros((t.size, 4), dtype=bool)
    sat[k < 100, 0] = True  # 100 ticks in [0, 2) s
    sat[(k >= 250) & (k < 300), 2] = True  # 50 ticks in [5, 6) s
    sat[k > 525, :] = True  # outside the window
    yaw_desat = (k % 4 == 0) & (k <= K_T1)  # 126 of the 501 window ticks

    euler = np.zeros((t.size, 3))
    ref = np.zeros((t.size, 3))
    euler[:, 0] = 0.1 * np.exp(-t / 0.5)  # roll error -> 0.02 rad at 0.5 ln 5 s
    euler[:, 1] = 0.05  # pitch error 0.05 rad throughout: never settles
    euler[200, 1] = 0.3  # spike at t = 4 s: the peak tilt
    euler[700, 1] = 0.9  # outside the window
    euler[:, 2] = -np.pi + 0.005  # yaw across the ±π seam: wrapped error 0.006 rad
    ref[:, 2] = np.pi - 0.001
    return make_record(t, north, east, alt, euler=euler, ref_euler=ref, u=u, rotor_sat=sat,
                       yaw_desat=yaw_desat, crashed=crashed, name="step")


def test_compute_metrics_position_settling_and_overshoot() -> None:
    m = compute_metrics(step_record())
    for pct, key in ((0.02, "settle_2pct_s"), (0.05, "settle_5pct_s")):
        for ax, tau in (("north", TAU_N), ("alt", TAU_A)):
            exp_t = -tau * math.log(pct)
            assert exp_t - 1e-9 <= m[key][ax] <= exp_t + DT + 1e-9, (key, ax)
        exp_e = continuous_settling(lambda tt: second_order(tt, ZETA_E, WN_E), pct, 10.0)
        assert exp_e - 1e-9 <= m[key]["east"] <= exp_e + DT + 1e-9, key
    assert m["overshoot_pct"]["north"] == 0.0
    assert m["overshoot_pct"]["alt"] == 0.0
    assert m["overshoot_pct"]["east"] == pytest.approx(second_order_overshoot_pct(ZETA_E), abs=0.05)
    for ax in ("north", "east", "alt"):
        assert 0.0 <= m["rms_ss_m"][ax] < 1e-3  # converged by [6, 10] s


def test_compute_metrics_controls_saturation_and_attitude() -> None:
    m = compute_metrics(step_record())
    assert m["n_ticks"] == 501
    assert m["tv_rate"]["U1"] == pytest.approx(100.0)
    assert m["tv_rate"]["U4"] == 0.0
    assert m["hf_frac"]["U1"] > 0.99
    assert m["hf_frac"]["U2"] > 0.99
    assert m["hf_frac"]["U3"] < 0.01
    assert m["hf_frac"]["U4"] == 0.0
    assert m["std_ss"]["U3"] == pytest.approx(0.1 / math.sqrt(2), rel=0.01)
    assert m["std_ss"]["U1"] == pytest.approx(1.0, abs=0.01)
    assert m["peak_abs"]["U1"] == pytest.approx(15.715)  # the 100 N after 10 s is excluded
    assert m["rms"]["U1"] == pytest.approx(math.sqrt(14.715**2 + 1.0), abs=0.01)
    assert m["rms"]["U4"] == pytest.approx(0.05)
    assert m["peak_abs"]["U4"] == pytest.approx(0.05)

    assert m["sat_frac"] == pytest.approx(150 / 501)
    assert m["rotor_sat_frac"] == pytest.approx([100 / 501, 0.0, 50 / 501, 0.0])
    assert m["yaw_desat_frac"] == pytest.approx(126 / 501)

    assert m["peak_tilt_deg"] == pytest.approx(math.degrees(0.3), abs=1e-3)
    roll_t = 0.5 * math.log(5.0)
    assert roll_t - 1e-9 <= m["angle_settle_s"]["roll"] <= roll_t + DT + 1e-9
    assert m["angle_settle_s"]["pitch"] is None
    assert m["angle_settle_s"]["yaw"] == 0.0  # wrapped: 0.006 rad, not ~2π
    assert m["angle_peak_err_deg"]["pitch"] == pytest.approx(math.degrees(0.3))
    assert m["angle_peak_err_deg"]["yaw"] == pytest.approx(math.degrees(0.006), abs=1e-9)
    assert m["angle_rms_ss_deg"]["pitch"] == pytest.approx(math.degrees(0.05))
    assert m["angle_rms_ss_deg"]["yaw"] == pytest.approx(math.degrees(0.006), abs=1e-9)
    assert m["angle_rms_ss_deg"]["roll"] < 1e-3
    assert m["crashed"] is False
    assert compute_metrics(step_record(crashed=True))["crashed"] is True


def test_compute_metrics_steady_rms_and_not_settled() -> None:
    t = tick_times()
    north = 1.0 + 0.01 * np.sin(2 * np.pi * 2.0 * t)  # RMS 0.01/√2 m, inside the 2 % band
    east = np.where(t <= 10.0 + 1e-9, 0.5, 1.0)  # only reaches the target after the window
    alt = np.full(t.size, 1.0 - 0.004)  # constant 4 mm low
    m = compute_metrics(make_record(t, north, east, alt))
    assert m["rms_ss_m"]["north"] == pytest.approx(0.01 / math.sqrt(2), rel=0.01)
    assert m["rms_ss_m"]["east"] == pytest.approx(0.5)
    assert m["rms_ss_m"]["alt"] == pytest.approx(0.004)
    assert m["settle_2pct_s"]["north"] == 0.0
    assert m["settle_2pct_s"]["east"] is None
    assert m["settle_5pct_s"]["east"] is None
    assert m["settle_2pct_s"]["alt"] == 0.0


def test_compute_metrics_tv_uses_window_length_not_tick_span() -> None:
    t = 0.01 + tick_times()  # ticks at 0.01, 0.03, ... : 500 ticks in [0, 10], spanning 9.98 s
    k = np.arange(t.size)
    u = np.column_stack([14.715 + np.where(k % 2 == 0, 1.0, -1.0), np.zeros((t.size, 3))])
    m = compute_metrics(make_record(t, u=u))
    assert m["n_ticks"] == 500
    assert m["tv_rate"]["U1"] == pytest.approx(499 * 2.0 / 10.0)  # T = t1 - t0 = 10 s


def test_compute_metrics_zero_step_axis_and_descending_altitude() -> None:
    t = tick_times()
    north = np.ones(t.size)
    east = np.zeros(t.size)
    east[150] = 0.03  # zero step: bands are 2 cm / 5 cm (1 m x pct)
    alt = 2.0 - second_order(t, 0.5, 4.0)  # descend from h = 2 to h = 1 with overshoot
    rec = make_record(t, north, east, alt, start_ned=(0.0, 0.0, -2.0), target_ned=(1.0, 0.0, -1.0))
    m = compute_metrics(rec)
    assert m["settle_2pct_s"]["east"] == pytest.approx(t[151])
    assert m["settle_5pct_s"]["east"] == 0.0
    assert m["overshoot_pct"]["east"] == 0.0
    assert m["overshoot_pct"]["alt"] == pytest.approx(second_order_overshoot_pct(0.5), abs=0.05)
    assert m["overshoot_pct"]["north"] == 0.0  # north step 0 -> 1 but already at 1, never beyond


def test_compute_metrics_window_and_json_ready() -> None:
    m = compute_metrics(step_record(), window_s=(0.0, 8.0))
    assert m["window_s"] == [0.0, 8.0]
    assert m["steady_window_s"] == [4.0, 8.0]
    assert m["n_ticks"] == 401
    text = json.dumps(compute_metrics(step_record()), allow_nan=False)

    def walk(x):
        if isinstance(x, dict):
            for v in x.values():
                walk(v)
        elif isinstance(x, list):
            for v in x:
                walk(v)
        else:
            assert x is None or type(x) in (float, bool, int, str), type(x)

    walk(json.loads(text))
    walk(compute_metrics(step_record()))  # native types before serialisation too
    with pytest.raises(ValueError):
        compute_metrics(step_record(), window_s=(20.0, 30.0))


def test_compute_metrics_nan_crash_gives_none_not_nan() -> None:
    t = tick_times()
    north = first_order(t, 0.5)
    north[300:] = np.nan
    m = compute_metrics(make_record(t, north=north, crashed=True))
    assert m["settle_2pct_s"]["north"] is None
    assert m["rms_ss_m"]["north"] is None
    json.dumps(m, allow_nan=False)


# ----------------------------------------------------------------------------------------------
# format_table / parse_table
# ----------------------------------------------------------------------------------------------
def study_results() -> dict[str, dict]:
    t = tick_times()
    rng = np.random.default_rng(1)
    noisy = make_record(
        t,
        north=first_order(t, 0.8) + 0.03 * rng.standard_normal(t.size),  # never settles at 2 %
        east=second_order(t, 0.3, 3.0),
        alt=first_order(t, 1.2) + 0.002 * rng.standard_normal(t.size),
        u=np.column_stack([14.7 + rng.standard_normal(t.size), 0.1 * rng.standard_normal((t.size, 3))]),
        rotor_sat=rng.random((t.size, 4)) < 0.05,
        name="raw_sign",
    )
    return {
        "raw_sign": compute_metrics(noisy),
        "kf_sat": compute_metrics(step_record()),
        "kf sat crashed": compute_metrics(step_record(crashed=True)),
    }


def test_table_round_trip_equals_compute_metrics() -> None:
    results = study_results()
    text = format_table(results)
    parsed = parse_table(text)
    assert list(parsed) == list(results)
    labels = [r.label for r in TABLE_ROWS]
    assert NOT_SETTLED in text
    for name, metrics in results.items():
        assert list(parsed[name]) == labels
        expected = table_values(metrics)
        for row in TABLE_ROWS:
            got, want = parsed[name][row.label], expected[row.label]
            if want is None:
                assert got is None, (name, row.label)
            else:
                assert got is not None, (name, row.label)
                assert abs(got - want) <= row.tolerance + 1e-9 * max(1.0, abs(want)), (name, row.label, got, want)


def test_table_rows_have_the_documented_units() -> None:
    results = study_results()
    parsed = parse_table(format_table(results))
    m = results["kf_sat"]
    p = parsed["kf_sat"]
    t = tick_times()
    offset = make_record(t, north=np.full(t.size, 1.0123), alt=np.full(t.size, 1.0 - 0.004))
    p_off = parse_table(format_table({"offset": compute_metrics(offset)}))["offset"]
    assert p_off["steady RMS north [mm]"] == pytest.approx(12.3, abs=0.005)
    assert p_off["steady RMS alt [mm]"] == pytest.approx(4.0, abs=0.005)
    assert p["sat_frac [%]"] == pytest.approx(100.0 * 150 / 501, abs=0.005)
    assert p["U1 TV rate [N/s]"] == pytest.approx(100.0, abs=0.005)
    assert p["overshoot east [%]"] == pytest.approx(second_order_overshoot_pct(ZETA_E), abs=0.06)
    assert p["crashed"] == 0.0
    assert parsed["kf sat crashed"]["crashed"] == 1.0
    assert parsed["raw_sign"]["settle 2% north [s]"] is None
    required = {"settle 2% north [s]", "settle 5% alt [s]", "overshoot alt [%]", "steady RMS alt [mm]",
                "U1 TV rate [N/s]", "U2 TV rate [N m/s]", "U3 TV rate [N m/s]", "U1 HF fraction [-]",
                "sat_frac [%]", "peak tilt [deg]", "crashed"}
    assert required <= set(p)


def test_table_rejects_unparseable_names_and_parse_ignores_surrounding_text() -> None:
    m = compute_metrics(step_record())
    with pytest.raises(ValueError):
        format_table({"a|b": m})
    text = "Study, seed 1\n\n" + format_table({"kf_sat": m}) + "\nn.s. = not settled\n"
    assert parse_table(text)["kf_sat"] == pytest.approx(
        {k: v for k, v in parse_table(format_table({"kf_sat": m}))["kf_sat"].items()}
    )
    with pytest.raises(ValueError):
        parse_table("no table here")
