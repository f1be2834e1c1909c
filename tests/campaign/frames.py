"""Hostile MAVLink input for the campaign: valid frames of random messages with hostile field values, random
bytes, and mutations of valid frames (bit flips, truncation, splices, duplicated and dropped bytes).

One generator serves two drivers: :class:`RandomSource` (a seeded ``random.Random``, for long runs) and
:class:`HypothesisSource` (``hypothesis`` draws, for CI tests that shrink a failure to a small example). Both
give the same distributions, so a long run explores what the CI tests explore, only more of it.

Field values mix uniform draws over the field's whole range with the values that break code: 0, +-1, 0.5, the
smallest denormal (1e-45), NaN, +-inf, +-3.4e38, integer limits. The messages the simulator handles are drawn
more often than the others, with the numbers that make them do something (command ids, mode numbers, real
parameter names), so the fuzz reaches the handlers instead of stopping at "unsupported".
"""

from __future__ import annotations

import math
import random
import struct

from pymavlink.dialects.v20 import common as mavcommon

__all__ = ["RandomSource", "HypothesisSource", "COMMON_MESSAGES", "HANDLED_MSG_IDS", "HOSTILE_FLOATS",
           "message_values", "encode", "gen_message_frame", "gen_bytes", "mutate", "gen_datagram", "frame_stream"]

#: Every message class of MAVLink ``common`` (id -> class).
COMMON_MESSAGES = dict(sorted(mavcommon.mavlink_map.items()))
#: Messages the bundled SITL handles (drawn more often).
HANDLED_MSG_IDS = (0, 4, 11, 20, 21, 23, 43, 66, 75, 76, 82, 111, 139)
#: Command numbers the SITL emulates, and a few it does not.
COMMANDS = (400, 176, 22, 21, 20, 510, 511, 512, 520, 0, 1, 16, 246, 65535)
#: Floats that break code.
HOSTILE_FLOATS = (0.0, -0.0, 1.0, -1.0, 0.5, 1e-45, -1e-45, 2.0, 4.0, 6.0, 9.0, 20.0, 148.0, 30.0, 242.0, 21196.0,
                  2989.0, 2.0 ** 31, 2.0 ** 24, 1e6, -1e6, 3.4e38, -3.4e38, math.nan, math.inf, -math.inf)
PARAM_NAMES = (b"COM_OF_LOSS_T", b"COM_OBL_RC_ACT", b"MPC_THR_HOVER", b"MC_ROLLRATE_MAX", b"MAV_SYS_ID",
               b"GUID_OPTIONS", b"GUID_TIMEOUT", b"WPNAV_SPEED_UP", b"SIM_RATE_TAU", b"COM_DISARM_LAND",
               b"NO_SUCH_PARAM", b"")

_INT_LIMITS = {"int8_t": (-2 ** 7, 2 ** 7 - 1), "uint8_t": (0, 2 ** 8 - 1), "int16_t": (-2 ** 15, 2 ** 15 - 1),
               "uint16_t": (0, 2 ** 16 - 1), "int32_t": (-2 ** 31, 2 ** 31 - 1), "uint32_t": (0, 2 ** 32 - 1),
               "int64_t": (-2 ** 63, 2 ** 63 - 1), "uint64_t": (0, 2 ** 64 - 1)}


class RandomSource:
    """Choices from a seeded ``random.Random``."""

    def __init__(self, seed: int) -> None:
        self.rng = random.Random(seed)

    def integer(self, lo: int, hi: int) -> int:
        """An integer in [lo, hi]."""
        return self.rng.randint(lo, hi)

    def choice(self, seq):
        """One element of ``seq``."""
        return seq[self.rng.randrange(len(seq))]

    def chance(self, p: float) -> bool:
        """True with probability ``p``."""
        return self.rng.random() < p

    def uniform(self, lo: float, hi: float) -> float:
        """A float in [lo, hi]."""
        return self.rng.uniform(lo, hi)

    def raw(self, n: int) -> bytes:
        """``n`` random bytes."""
        return self.rng.randbytes(n)


class HypothesisSource:
    """Choices drawn from hypothesis (``data.draw``), so a failing input shrinks."""

    def __init__(self, draw) -> None:
        from hypothesis import strategies as st

        self._draw = draw
        self._st = st

    def integer(self, lo: int, hi: int) -> int:
        return self._draw(self._st.integers(lo, hi))

    def choice(self, seq):
        return self._draw(self._st.sampled_from(seq))

    def chance(self, p: float) -> bool:
        return self.integer(0, 999) < int(p * 1000)

    def uniform(self, lo: float, hi: float) -> float:
        return self._draw(self._st.floats(lo, hi))

    def raw(self, n: int) -> bytes:
        return self._draw(self._st.binary(min_size=n, max_size=n))


def _float(src, ftype: str) -> float:
    r = src.integer(0, 9)
    if r < 4:
        return src.choice(HOSTILE_FLOATS)
    if r < 7:
        return src.uniform(-10.0, 10.0)
    if r < 8:
        return src.uniform(-1e30, 1e30)
    # any bit pattern (float32 fields: NaN payloads, denormals)
    if ftype == "float":
        return struct.unpack("<f", src.raw(4))[0]
    return struct.unpack("<d", src.raw(8))[0]


def _int(src, ftype: str) -> int:
    lo, hi = _INT_LIMITS[ftype]
    r = src.integer(0, 9)
    if r < 4:
        return src.choice(tuple(v for v in (0, 1, 2, hi, lo, hi - 1, lo + 1) if lo <= v <= hi))
    if r < 7:
        return src.integer(max(lo, -10), min(hi, 300))
    return src.integer(lo, hi)


def _value(src, ftype: str, name: str, msg_id: int):
    v = _special(src, ftype, name, msg_id)
    if v is not None:
        lo, hi = _INT_LIMITS.get(ftype, (-math.inf, math.inf))
        if lo <= v <= hi:
            return v
    if ftype in ("float", "double"):
        return _float(src, ftype)
    return _int(src, ftype)


def _special(src, ftype: str, name: str, msg_id: int):
    """A value that makes a handled message do something, or None."""
    if name in ("target_system",):
        return src.choice((0, 1, 1, 1, 2, 255))
    if name in ("target_component",):
        return src.choice((0, 1, 1, 1, 190, 255))
    if name == "id" and src.chance(0.5):  # a payload field called id: make it look like a message id
        return src.choice(HANDLED_MSG_IDS)
    if name == "command" and src.chance(0.8):
        return src.choice(COMMANDS)
    if name == "custom_mode" and src.chance(0.7):
        return src.choice((0, 2, 4, 5, 6, 9, 20, 3 << 16, 6 << 16, (3 << 24) | (4 << 16), (6 << 24) | (4 << 16),
                           (2 << 24) | (4 << 16), 7 << 16))
    if name == "base_mode" and src.chance(0.7):
        return src.choice((1, 0, 129, 217))
    if name == "param_id" and src.chance(0.8):
        return src.choice(PARAM_NAMES)
    if name == "param_type" and src.chance(0.6):
        return src.choice((6, 9, 1, 0, 10, 11, 255))
    if name == "type_mask" and msg_id == 82 and src.chance(0.7):
        return src.choice((7, 0, 128, 0xC7, 32 | 7, 64 | 7, 135, 1, 255))
    return None


def message_values(src, cls) -> dict:
    """Field values (by name) of one message of class ``cls``."""
    out = {}
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))  # array_lengths follow the wire order
    for name, ftype in zip(cls.fieldnames, cls.fieldtypes):
        n = lengths[name]
        if ftype == "char":
            if name == "param_id" and src.chance(0.8):
                out[name] = src.choice(PARAM_NAMES)
            else:
                out[name] = src.raw(src.integer(0, n or 1))
            continue
        if n:
            if name == "q" and src.chance(0.5):
                out[name] = [src.choice((1.0, 0.7071, 0.0, 1.0005, 0.9, math.nan)), 0.0,
                             src.choice((0.0, 0.1, -0.7071)), 0.0]
            else:
                out[name] = [_value(src, ftype, name, cls.id) for _ in range(n)]
        else:
            out[name] = _value(src, ftype, name, cls.id)
    return out


def encode(cls, values: dict, src_system: int = 255, src_component: int = 190, seq: int = 0) -> bytes:
    """One MAVLink 2 frame of ``cls`` with ``values`` (pymavlink packs it, CRC included)."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    mav = mavlink.MAVLink(None, src_system, src_component)
    mav.seq = seq & 0xFF
    return bytes(cls(**values).pack(mav))


def gen_message_frame(src) -> bytes:
    """A valid frame: a handled message (60 %) or any message of ``common``, with hostile values."""
    if src.chance(0.6):
        cls = COMMON_MESSAGES[src.choice(HANDLED_MSG_IDS)]
    else:
        cls = COMMON_MESSAGES[src.choice(tuple(COMMON_MESSAGES))]
    sysid = src.choice((255, 255, 1, 2, 0))
    return encode(cls, message_values(src, cls), sysid, src.choice((190, 0, 1)), src.integer(0, 255))


def gen_bytes(src) -> bytes:
    """Random bytes, sometimes behind a MAVLink magic byte so the framer has to look further."""
    data = src.raw(src.integer(0, 300))
    if src.chance(0.5):
        data = bytes((src.choice((0xFD, 0xFE)),)) + data
    return data


def mutate(src, frame: bytes, other: bytes) -> bytes:
    """A damaged copy of ``frame`` (``other``: a second frame for splices)."""
    b = bytearray(frame)
    op = src.integer(0, 6)
    if op == 0 and b:                      # bit flips
        for _ in range(src.integer(1, 4)):
            i = src.integer(0, len(b) - 1)
            b[i] ^= 1 << src.integer(0, 7)
    elif op == 1 and b:                    # truncation
        b = b[:src.integer(0, len(b) - 1)]
    elif op == 2:                          # splice: head of one frame, tail of another
        b = b[:src.integer(0, len(b))] + bytearray(other[src.integer(0, len(other)):])
    elif op == 3 and b:                    # header field rewritten (length, flags, message id)
        i = src.choice(tuple(range(1, min(len(b), 10))))
        b[i] = src.integer(0, 255)
    elif op == 4 and b:                    # bytes duplicated
        i = src.integer(0, len(b) - 1)
        b[i:i] = b[i:i + src.integer(1, 8)]
    elif op == 5 and b:                    # bytes dropped
        i = src.integer(0, len(b) - 1)
        del b[i:i + src.integer(1, 8)]
    else:                                  # frames glued together with junk between
        b = b + bytearray(src.raw(src.integer(0, 6))) + bytearray(other)
    return bytes(b)


def gen_datagram(src) -> tuple[str, bytes]:
    """(kind, bytes) of one hostile datagram: 'valid' (55 %), 'mutated' (30 %) or 'random' (15 %)."""
    r = src.integer(0, 99)
    if r < 55:
        return "valid", gen_message_frame(src)
    if r < 85:
        return "mutated", mutate(src, gen_message_frame(src), gen_message_frame(src))
    return "random", gen_bytes(src)


def frame_stream(seed: int, n: int):
    """``n`` hostile datagrams from ``seed`` (kind, bytes), reproducibly."""
    src = RandomSource(seed)
    for _ in range(n):
        yield gen_datagram(src)
