"""How much loop delay a roll/pitch law tolerates through an autopilot's rate loop, for the loops and
controllers flightctl has met (docs/real-drone.md §11, "Which roll/pitch law an autopilot's rate loop can
carry"):

    python -m tests.firmware.rate_margin

The model and its limits are :mod:`flightctl.control.loop_margin`'s (one axis, linearised inside the boundary
layer; the delays as Padé approximants); its closed-form checks are in ``tests/unit/test_loop_margin.py``.
flightctl itself refuses rates output before arming where the law is unstable on the rate loop identify
measured (:meth:`flightctl.session.sequence.FlightSequence._check_rate_law`). ArduCopter is not in the table: it
integrates a body-rate command into its attitude target, so its doublet fit is not the loop modelled here.
"""

from __future__ import annotations

from flightctl.control.loop_margin import (attitude_rate_law, delay_margin_s, first_order_loop, max_pole_real,
                                           second_order_loop, smc_rate_law)

#: the loops (docs/sitl.md, docs/real-drone.md §9) and the controllers (params/) of the table
TICK_HOLD_S = 0.0025                       # half of a 200 Hz tick: the setpoint is held for a tick
LOOPS = {
    "bundled SITL, first order 0.05 s (its default)": first_order_loop(0.05),
    "bundled SITL, PX4 model (sitl.px4.rate_model=px4; roll)": second_order_loop(17.0, 0.65),
    "real PX4 SIH, identified (roll 56 ms + 33 ms, gain 1.10)": first_order_loop(0.056, 0.033, 1.10),
}
LAWS = {
    "default (lambda 16, k 20, Phi 0.3), lead 0.0525 s": smc_rate_law(0.0525, 16.0, 20.0, 0.3),
    "default, lead 0.0785 s (the PX4 model's lag)": smc_rate_law(0.0785, 16.0, 20.0, 0.3),
    "default, lead 0.090 s (PX4 SIH's tau + delay)": smc_rate_law(0.090, 16.0, 20.0, 0.3),
    "PX4 SIH controller (lambda 8, k 7, Phi 1.0), lead 0.1 s": smc_rate_law(0.1, 8.0, 7.0, 1.0),
    "the same, lead 0.0785 s (flightctl's gains on PX4)": smc_rate_law(0.0785, 8.0, 7.0, 1.0),
    "attitude error to rate, K 4 /s": attitude_rate_law(4.0),
    "attitude error to rate, K 6.5 /s (PX4's MC_ROLL_P)": attitude_rate_law(6.5),
}


def main() -> int:
    print(f"loop delay besides the rate loop's own: {1e3 * TICK_HOLD_S:.1f} ms (half a 200 Hz tick); the margin is "
          "the extra round-trip delay (link both ways, estimator lag) the axis tolerates")
    for loop_name, loop in LOOPS.items():
        print(loop_name)
        for law_name, law in LAWS.items():
            re = max_pole_real(loop, law, TICK_HOLD_S)
            margin = delay_margin_s(loop, law, TICK_HOLD_S)
            verdict = "unstable" if re >= 0 else f"margin {1e3 * margin:6.1f} ms"
            print(f"   {law_name:58s} slowest pole {re:+7.2f} /s   {verdict}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
