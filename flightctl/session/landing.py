"""A flight session's landing: when the mission is over, and a touchdown the estimate does not see.

A mixin of :class:`flightctl.session.flight.FlightSession` (no I/O): the mission is over when the failsafe left
nominal, when the landing is handed to the autopilot's land mode for the last centimetres (ArduPilot; PX4 on a
live link), or when the motors idle on the ground; and a descent that stalls above the landing reference (the
ground higher than the estimate's) is a touchdown.
"""

from __future__ import annotations

from flightctl.autopilots import ardupilot as apm
from flightctl.safety.failsafe import NOMINAL
from flightctl.session.options import (LANDED_ON_GROUND, TOUCHDOWN_FRESH_US, TOUCHDOWN_GAP_M, TOUCHDOWN_STALL_S,
                                       TOUCHDOWN_STALL_SPEED_M_S)


class Landing:
    """The landing's decisions of a :class:`~flightctl.session.flight.FlightSession` (module docstring)."""

    def _touchdown_check(self, tick, t_us: int) -> None:
        """Landing: the ground may be higher than the estimate's (PX4 SIH's EKF2 height drifts 0.2-0.6 m in a
        flight), and then the altitude rule that idles the motors 5 cm above it never fires: the vehicle
        pushed against the pad for a minute. When the reference is below the estimate by more than
        :data:`TOUCHDOWN_GAP_M` and the estimate has not descended for :data:`TOUCHDOWN_STALL_S`, the vehicle
        is on the ground: idle now (from the next tick; the autopilot's land detector then confirms it)."""
        est, ref = tick.est, tick.ref
        pos = self.last_t_us.get("PositionSample")
        # only on fresh telemetry: in a gap the estimate stops moving too, and idling then dropped the vehicle
        # from the air (a 1 s downlink blackout in the landing: "Crash detected")
        fresh = pos is not None and self._now_us - pos[1] < TOUCHDOWN_FRESH_US
        stalled = (fresh and abs(est.vel_ned_m_s[2]) < TOUCHDOWN_STALL_SPEED_M_S
                   and ref.pos_ned_m[2] - est.pos_ned_m[2] > TOUCHDOWN_GAP_M)
        if not stalled:
            self._stall_since_us = None
            return
        if self._stall_since_us is None:
            self._stall_since_us = t_us
        elif t_us - self._stall_since_us >= TOUCHDOWN_STALL_S * 1e6 and self._hands_over_landing():
            self._land_handover = True        # the autopilot's land mode and land detector take it from here
            self.log(f"touchdown: not descending for {TOUCHDOWN_STALL_S:.1f} s, "
                     f"{ref.pos_ned_m[2] - est.pos_ned_m[2]:.2f} m above the landing reference: handing over")
        elif t_us - self._stall_since_us >= TOUCHDOWN_STALL_S * 1e6:
            self.core.controller.idle = True
            self.log(f"touchdown: not descending for {TOUCHDOWN_STALL_S:.1f} s, "
                     f"{ref.pos_ned_m[2] - est.pos_ned_m[2]:.2f} m above the landing reference: motors to idle")

    def _hands_over_landing(self) -> bool:
        """Whether the last centimetres of the landing go to the autopilot's land mode (:meth:`_mission_over`):
        ArduPilot always, PX4 on a live link (the bundled SITL in lockstep idles on the estimate's ground)."""
        return self._ardupilot or (self.hb is not None and self.hb.autopilot == "PX4" and not self._lockstep)

    def _mission_over(self) -> bool:
        d = getattr(self, "decision", None)
        if d is not None and d.state != NOMINAL:
            return True
        # ArduPilot's LAND mode takes the last centimetres (its land detector does not fire in GUIDED_NOGPS);
        # so does a live PX4's AUTO.LAND: real SIH's height drifts by decimetres in a flight, and idling the
        # motors where the estimate puts the ground dropped the vehicle 0.2 m ("impact at 2.1 m/s")
        if self._land_handover:
            return True
        if self._hands_over_landing() and self.last_tick is not None:
            tick = self.last_tick[1]
            if tick.ref.landing and self.core.controller.ground_down_m - tick.est.pos_ned_m[2] < apm.LAND_HANDOVER_M:
                self._land_handover = True
                return True
        if self.opts.setpoints is not None:
            return self.opts.setpoints.over(self)
        if not self.core.controller.idle:
            return False
        on_ground = self.landed_state == LANDED_ON_GROUND if self.landed_state is not None else True
        return on_ground or not self.hb.armed
