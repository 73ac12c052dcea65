"""Wire codec: a msgpack envelope [kind, schema version, body] and a decoder that drops and counts.

Time base: every message's `t_s` is wall-clock seconds (time.time()) of the sending host. Hosts
in a swarm run chrony/NTP against one source (on loopback they share the clock), so times compare
across processes to a few ms. Zenoh's HLC timestamps (Session.new_timestamp) order samples but are
not used for control; trajectories are functions of absolute wall-clock time.
"""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Callable, Collection
from typing import TypeVar, cast

import msgspec

from swarmpilot.comms.messages import MESSAGE_TYPES, Mission, Obstacle, _Msg

M = TypeVar("M", bound=_Msg)

# Drop reasons, one counter each.
OVERSIZED = "oversized"
MALFORMED = "malformed"  # not msgpack, or not an envelope
WRONG_KIND = "wrong_kind"  # an envelope of another message type on this key
VERSION = "version"  # schema version we do not speak
INVALID = "invalid"  # well-formed but a field is missing, mistyped, non-finite or out of range
UNKNOWN_SENDER = "unknown_sender"  # not in the roster
KEY_MISMATCH = "key_mismatch"  # the key names another vehicle/obstacle/target than the body
HANDLER_ERROR = "handler_error"  # the application callback raised
DROP_REASONS = (OVERSIZED, MALFORMED, WRONG_KIND, VERSION, INVALID, UNKNOWN_SENDER, KEY_MISMATCH,
                HANDLER_ERROR)

DEFAULT_MAX_BYTES = 64 * 1024
# Missions carry the whole known map; allow more for them.
DEFAULT_MAX_BYTES_BY_KIND = {Mission.KIND: 4 * 1024 * 1024, Obstacle.KIND: 256 * 1024}

_HEADER = msgspec.msgpack.Decoder(tuple[str, int, msgspec.Raw])
_ENCODER = msgspec.msgpack.Encoder()
_DECODERS = {cls.KIND: msgspec.msgpack.Decoder(cls) for cls in MESSAGE_TYPES}


class DropCounters:
    """Thread-safe counters of dropped samples per (message kind, reason), plus accepted ones."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._dropped: Counter[tuple[str, str]] = Counter()
        self._accepted: Counter[str] = Counter()

    def drop(self, kind: str, reason: str) -> None:
        with self._lock:
            self._dropped[(kind, reason)] += 1

    def accept(self, kind: str) -> None:
        with self._lock:
            self._accepted[kind] += 1

    def by_reason(self) -> dict[str, int]:
        with self._lock:
            out: Counter[str] = Counter()
            for (_, reason), n in self._dropped.items():
                out[reason] += n
            return dict(out)

    def dropped(self) -> dict[tuple[str, str], int]:
        with self._lock:
            return dict(self._dropped)

    def accepted(self) -> dict[str, int]:
        with self._lock:
            return dict(self._accepted)

    @property
    def total_dropped(self) -> int:
        with self._lock:
            return sum(self._dropped.values())


def encode(msg: _Msg) -> bytes:
    """Envelope and encode a (validated) message."""
    return _ENCODER.encode((msg.KIND, msg.SCHEMA_VERSION, msg))


class Decoder:
    """Decode samples of one message type; anything unacceptable is dropped, counted, returns None.

    `roster`: the node ids allowed to send this type (None = any well-formed id). `check` is an
    optional extra predicate (e.g. the key matches the body) whose failure counts as KEY_MISMATCH.
    """

    def __init__(self, cls: type[M], counters: DropCounters, *, max_bytes: int | None = None,
                 roster: Collection[str] | None = None) -> None:
        self.cls = cls
        self.counters = counters
        self.max_bytes = max_bytes or DEFAULT_MAX_BYTES_BY_KIND.get(cls.KIND, DEFAULT_MAX_BYTES)
        self.roster = None if roster is None else frozenset(roster)
        self._body = _DECODERS[cls.KIND]

    def decode(self, data: bytes | bytearray | memoryview,
               check: Callable[[M], bool] | None = None) -> M | None:
        kind = self.cls.KIND
        if len(data) > self.max_bytes:
            self.counters.drop(kind, OVERSIZED)
            return None
        try:
            tag, version, body = _HEADER.decode(data)
        except Exception:  # msgspec raises DecodeError/ValidationError; anything else is still junk
            self.counters.drop(kind, MALFORMED)
            return None
        if tag != kind:
            self.counters.drop(kind, WRONG_KIND)
            return None
        if version != self.cls.SCHEMA_VERSION:
            self.counters.drop(kind, VERSION)
            return None
        try:
            msg = cast(M, self._body.decode(body))
        except msgspec.ValidationError:
            self.counters.drop(kind, INVALID)
            return None
        except Exception:
            self.counters.drop(kind, MALFORMED)
            return None
        if self.roster is not None and msg.sender() not in self.roster:
            self.counters.drop(kind, UNKNOWN_SENDER)
            return None
        if check is not None:
            try:
                ok = check(msg)
            except Exception:
                ok = False
            if not ok:
                self.counters.drop(kind, KEY_MISMATCH)
                return None
        self.counters.accept(kind)
        return msg  # type: ignore[return-value]
