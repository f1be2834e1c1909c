"""The compiled twins of the frame helpers that more than one numba kernel calls, each compiled once.

numba can only call compiled functions from compiled code, so a kernel that calls a frame transform or
the tilt inversion needs that function compiled (:func:`flightctl.jit.jit`). This module sits in the
bottom layer with :mod:`flightctl.frames`: it imports only frames and the jit helper, never a layer above.
The kernels of the controller (:mod:`flightctl.control.smc_kernel`, :mod:`flightctl.control.mapping_kernel`),
the mission reference (:mod:`flightctl.guidance.segments`) and the estimators
(:mod:`flightctl.estimation.kalman_kernels`, :mod:`flightctl.estimation.sensor_kernels`) take them from here:
one dispatcher per function, built from the function itself (its formula stays written once, in frames.py),
and compiled once per process.
"""

from __future__ import annotations

from flightctl import frames
from flightctl.jit import jit

wrap_pi = jit(frames.wrap_pi)
rotation_body_to_ned = jit(frames.rotation_body_to_ned)
body_rates_to_euler_rates = jit(frames.body_rates_to_euler_rates)
euler_rates_to_body_rates = jit(frames.euler_rates_to_body_rates)
quaternion_multiply = jit(frames.quaternion_multiply)
tilt_from_accel = jit(frames.tilt_from_accel)
