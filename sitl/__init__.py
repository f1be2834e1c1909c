"""sitl: the bundled quadcopter simulator: truth physics, mixer, sensors and wind (the paper's vehicle), an
emulated PX4 / ArduPilot autopilot (modes, arming, offboard rules, inner loops, failsafes), and a MAVLink
server (UDP/TCP, real-time or faster pacing, lockstep, link faults, signing). See docs/sitl.md.

It may use flightctl's types, frames and config, never its estimator or controller, so that the
simulator cannot cheat (docs/architecture.md).
"""
