"""A flight session's landing: a touchdown the estimate does not see, and who takes the last centimetres.

:class:`Touchdown` owns the landing's state (when the descent stalled, whether the landing was handed to the
autopilot's land mode); :func:`hands_over_landing` says who lands. Neither reads the session: the tick's
estimate and reference and the telemetry's freshness are passed in. :meth:`FlightSession._mission_over` uses them
to say when the mission is over.
"""

from __future__ import annotations

from flightctl.autopilots import ardupilot as apm
from flightctl.session.options import TOUCHDOWN_GAP_M, TOUCHDOWN_STALL_S, TOUCHDOWN_STALL_SPEED_M_S

#: :meth:`Touchdown.step`'s verdicts: the motors to idle (the landing is ours), or the landing handed over
IDLE, HANDOVER = "idle", "handover"


def hands_over_landing(ardupilot: bool, autopilot: str | None, lockstep: bool) -> bool:
    """Whether the last centimetres of the landing go to the autopilot's land mode: ArduPilot always (its land
    detector does not fire in GUIDED_NOGPS), PX4 on a live link (real SIH's height drifts by decimetres in a
    flight, and idling the motors where the estimate puts the ground dropped the vehicle 0.2 m); the bundled
    SITL in lockstep idles on the estimate's ground."""
    return ardupilot or (autopilot == "PX4" and not lockstep)


class Touchdown:
    """The landing's touchdown, from the estimate (module docstring)."""

    def __init__(self) -> None:
        self.stall_since_us = None       # when the descent stalled [us, autopilot clock]
        #: the landing was handed to the autopilot's land mode for the last centimetres
        self.handover = False

    def step(self, est, ref, t_us: int, fresh: bool, hands_over: bool) -> str | None:
        """One landing tick at t_us [us]: :data:`IDLE` or :data:`HANDOVER` while the vehicle is on the ground
        (the session acts on the first; the landing's ticks end with it), else None.

        The ground may be higher than the estimate's (PX4 SIH's EKF2 height drifts 0.2-0.6 m in a flight), and
        then the altitude rule that idles the motors 5 cm above it never fires: the vehicle pushed against the pad
        for a minute. When the reference ``ref`` is below the estimate ``est`` by more than
        :data:`TOUCHDOWN_GAP_M` and the estimate has not descended for :data:`TOUCHDOWN_STALL_S`, the vehicle is on
        the ground: idle now, or hand over (``hands_over``: :func:`hands_over_landing`). Judged only on ``fresh``
        position telemetry: in a gap the estimate stops moving too, and idling then dropped the vehicle from the
        air (a 1 s downlink blackout in the landing: "Crash detected")."""
        stalled = (fresh and abs(est.vel_ned_m_s[2]) < TOUCHDOWN_STALL_SPEED_M_S
                   and ref.pos_ned_m[2] - est.pos_ned_m[2] > TOUCHDOWN_GAP_M)
        if not stalled:
            self.stall_since_us = None
            return None
        if self.stall_since_us is None:
            self.stall_since_us = t_us
            return None
        if t_us - self.stall_since_us < TOUCHDOWN_STALL_S * 1e6:
            return None
        if hands_over:
            self.handover = True          # the autopilot's land mode and land detector take it from here
            return HANDOVER
        return IDLE

    def below_handover(self, tick, controller) -> bool:
        """The landing reference's tick within apm.LAND_HANDOVER_M of the controller's ground
        (``controller.ground_down_m``, NED down [m]): the landing is handed over from here (once true, it stays)."""
        if tick.ref.landing and controller.ground_down_m - tick.est.pos_ned_m[2] < apm.LAND_HANDOVER_M:
            self.handover = True
        return self.handover
