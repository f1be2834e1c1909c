"""Sans-IO MAVLink for the companion: :class:`Codec` (bytes <-> typed events and setpoints) and mode helpers."""

from flightctl.mavlink.codec import (Codec, CodecStats, ardupilot_mode_name, ardupilot_mode_number, autopilot_kind,
                                     decode_mode, decode_px4_mode, px4_custom_mode, px4_mode_from_name,
                                     signing_timestamp, timesync_offset_ns)
from flightctl.mavlink.events import (ActuatorOutputs, BodyRates, CommandAck, ExtendedSysState, Heartbeat,
                                      LocalPosition, ParamValue, RangeSample, StatusText, SysStatus, Timesync)

__all__ = ["Codec", "CodecStats", "ardupilot_mode_name", "ardupilot_mode_number", "autopilot_kind", "decode_mode",
           "decode_px4_mode", "px4_custom_mode", "px4_mode_from_name", "signing_timestamp", "timesync_offset_ns",
           "ActuatorOutputs", "BodyRates", "CommandAck", "ExtendedSysState", "Heartbeat", "LocalPosition",
           "ParamValue", "RangeSample", "StatusText", "SysStatus", "Timesync"]
