"""Fly flightctl's mission from a Python script and read the summary.

    python examples/fly_from_python.py                       # the bundled SITL, in this process (lockstep)
    python examples/fly_from_python.py --profile short --switching super_twisting --rate 100
    python examples/fly_from_python.py --connect udpin:0.0.0.0:14540   # a real autopilot: read docs/real-drone.md

Exit code: 0 when the mission completed, else that of ``flightctl`` (api.exit_code).
"""

import argparse
import sys

from flightctl import api


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--connect", default=None, help="autopilot link URL (default: the bundled SITL, in-process)")
    p.add_argument("--profile", default=None, help="mission profile (default: the params' mission.default)")
    p.add_argument("--switching", default=None, choices=("sign", "sat", "super_twisting"), help="switching law")
    p.add_argument("--rate", type=float, default=None, help="control rate [Hz] (default: sim.control_rate_hz)")
    args = p.parse_args(argv)

    overrides = [] if args.switching is None else [f"controller.switching={args.switching}"]
    params = api.load_params(overrides=overrides, rate_hz=args.rate)          # the installed defaults + overrides
    sitl = None if args.connect else "in-process"
    with api.connect(params, args.connect, sitl=sitl) as vehicle:
        print(f"connected: {vehicle.description}")
        summary = vehicle.fly(profile=args.profile, log=lambda line: print(f"  {line}"))

    print(f"completed: {summary.completed} ({summary.message})")
    print(f"loop rate: {summary.loop_rate_hz:.0f} Hz; setpoints sent: {summary.setpoints_sent}; "
          f"failsafe: {summary.failsafe}")
    settle = summary.metrics.get("settle_5pct_s") or {}
    print("5 % settling time [s]: " + ", ".join(f"{axis} {'n.s.' if t is None else f'{t:.2f}'}"
                                                for axis, t in settle.items()))
    return api.exit_code(summary)


if __name__ == "__main__":
    sys.exit(main())
