"""flightctl: a MAVLink flight-controller companion implementing the sliding-mode controller and
Kalman filters of Darwito & Agustina (2023), corrected as in docs/model.md.

Conventions (stated once, in :mod:`flightctl.frames`): SI units, world frame NED, body frame FRD,
ZYX Euler angles, quaternions (w, x, y, z) rotating FRD body vectors into NED.

Command line: ``flightctl`` (:mod:`flightctl.cli`). From a script: :mod:`flightctl.api` (load the params,
connect, fly a profile, read the summary). The package is typed (``py.typed``).
"""

__version__ = "0.1.0"
