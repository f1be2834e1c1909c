"""sitl: the bundled quadcopter simulator (truth physics, mixer, sensors, wind).

It may use flightctl's types, frames and config, never its estimator or controller, so that the
simulator cannot cheat (docs/architecture.md).
"""
