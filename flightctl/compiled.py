"""The compiled twins of the pure helpers that more than one numba kernel calls, each compiled once.

numba can only call compiled functions from compiled code, so a kernel that calls a frame transform or
the smooth step needs that function compiled (:func:`flightctl.jit.jit`). The kernels of the controller
(:mod:`flightctl.control.smc_kernel`, :mod:`flightctl.control.mapping_kernel`), the mission reference
(:mod:`flightctl.guidance.segments`) and the estimators (:mod:`flightctl.estimation.kalman_kernels`,
:mod:`flightctl.estimation.sensor_kernels`) take them from here: one dispatcher per function, built from
the function itself (its formula stays written once, in its own module), and compiled once per process.
"""

from __future__ import annotations

from flightctl import frames
from flightctl.control import tilt
from flightctl.guidance import trajectory
from flightctl.jit import jit

wrap_pi = jit(frames.wrap_pi)
rotation_body_to_ned = jit(frames.rotation_body_to_ned)
body_rates_to_euler_rates = jit(frames.body_rates_to_euler_rates)
euler_rates_to_body_rates = jit(frames.euler_rates_to_body_rates)
quaternion_multiply = jit(frames.quaternion_multiply)
tilt_from_accel = jit(tilt.tilt_from_accel)
smooth_step = jit(trajectory.smooth_step)
