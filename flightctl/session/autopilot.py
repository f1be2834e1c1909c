"""What the autopilot has said to a flight session: its heartbeat, its answers, its parameters and reports.

:class:`AutopilotState` owns them (no I/O, no session): the autopilot to fly chosen from the heartbeats heard
(the --target-system, else the first rotorcraft autopilot as component 1) and followed from then on; the
command acks, parameter values, status texts, PX4's events, AUTOPILOT_VERSION, the landed state and the pre-arm
flag, kept for the sequence and the failsafe. The arrival snapshot is passed in.
"""

from __future__ import annotations

from collections import deque

from flightctl.session.options import (COMPANION_SYSID, MAV_AUTOPILOT_INVALID, MAV_COMP_ID_AUTOPILOT1, VEHICLE_TYPES,
                                       TargetError)


class AutopilotState:
    """The autopilot's word (module docstring).

    Parameters
    ----------
    codec : flightctl.mavlink.codec.Codec (its target is set once the autopilot is chosen; its ``heard`` table
        says which autopilots were heard); target_system, target_component : the --target-system (0: choose).
    """

    def __init__(self, codec, target_system: int = 0, target_component: int = 0) -> None:
        self.codec = codec
        self.target_system, self.target_component = target_system, target_component
        self.hb = None                     # the followed autopilot's newest HEARTBEAT (events.Heartbeat)
        self.hb_rx_us = None               # its arrival snapshot [us]
        self.acks: dict = {}               # command id -> newest COMMAND_ACK to us
        self.params: dict = {}             # name -> newest PARAM_VALUE
        self.statustext: deque = deque(maxlen=20)
        #: PX4's EVENT messages (its status reports to a link that sent no GCS heartbeat): the newest few
        self.events: deque = deque(maxlen=20)
        self.version = None                # AUTOPILOT_VERSION
        self.landed_state: int | None = None
        self.prearm_ok: bool | None = None

    def follows(self, e) -> bool:
        """Whether a HEARTBEAT is of the autopilot flown (the first one chosen: :meth:`is_target`; the codec
        drops the others' messages from then on) and is an autopilot's (then the caller takes it: :meth:`heard`)."""
        if self.hb is None:
            if not self.is_target(e):
                return False
            self.codec.target_system, self.codec.target_component = e.sysid, e.compid
        elif (e.sysid, e.compid) != (self.hb.sysid, self.hb.compid):
            return False
        return e.is_autopilot

    def heard(self, e, now_us: int) -> None:
        """The followed autopilot's HEARTBEAT, arrived at now_us [us]."""
        self.hb, self.hb_rx_us = e, now_us

    def is_target(self, e) -> bool:
        """Whether a heartbeat is of the autopilot to fly: the --target-system (and component) when given, else
        an autopilot (MAV_AUTOPILOT not INVALID) of a rotorcraft (:data:`VEHICLE_TYPES`) as component 1."""
        if not e.is_autopilot:
            return False
        if self.target_system:
            return e.sysid == self.target_system and (not self.target_component or e.compid == self.target_component)
        return e.mav_type in VEHICLE_TYPES and e.compid == MAV_COMP_ID_AUTOPILOT1

    def heard_autopilots(self) -> list:
        """The (system, component) pairs heard as autopilots that :meth:`is_target` would choose (without a
        --target-system): more than one is an ambiguous choice."""
        if self.target_system:
            return []
        return sorted(k for k, (ap, kind) in self.codec.heard.items()
                      if ap != MAV_AUTOPILOT_INVALID and kind in VEHICLE_TYPES and k[1] == MAV_COMP_ID_AUTOPILOT1)

    def check_one(self) -> None:
        """Refuse (TargetError, exit 2) when two autopilots have been heard and none was named."""
        heard = self.heard_autopilots()
        if len({k[0] for k in heard}) > 1:
            raise TargetError("two or more autopilots on the link (systems "
                              + ", ".join(str(k[0]) for k in heard) + "): choose one with --target-system")

    def on_ack(self, e) -> bool:
        """A COMMAND_ACK; False when it answers another system's command (a ground station's, with --forward)."""
        if e.target_system not in (0, COMPANION_SYSID):
            return False
        self.acks[e.command] = e
        return True

    def last_status(self) -> str:
        """The autopilot's last status text, for a refusal's message. PX4 sends STATUSTEXT only to a link that
        sent a GCS heartbeat (we announce as an onboard controller): then its last EVENT ids (the texts are in
        the firmware's event metadata, which flightctl does not read)."""
        if self.statustext:
            return self.statustext[-1]
        if self.events:
            ids = ", ".join(f"0x{e.event_id:08x}" for e in list(self.events)[-3:])
            return f"no STATUSTEXT (PX4 reports to onboard links by EVENT only; last event ids {ids})"
        return "no STATUSTEXT"
