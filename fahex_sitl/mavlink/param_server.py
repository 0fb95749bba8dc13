"""Parameters: a typed store and the MAVLink parameter protocol (devguide services/parameter.md, PX4 encoding).

:class:`ParamStore` holds declared parameters, each a :class:`ParamSpec` with a name (≤ 16 ASCII characters), a type
(``MAV_PARAM_TYPE_REAL32`` or ``MAV_PARAM_TYPE_INT32``), a default, optional min/max, a unit, a description and an
optional on-change callback that can veto a change. Indices are the declaration order and never change.

:class:`ParamServer` is the protocol state machine (messages and the current time in, messages to
send out; no sockets, no clock):

- ``PARAM_REQUEST_LIST`` → every parameter as ``PARAM_VALUE`` (``param_count``, ``param_index`` 0…N−1), paced by
  :meth:`ParamServer.tick` at ``rate_hz`` (default 100/s, at most ``burst`` per tick). A second request while
  streaming re-queues every parameter without restarting, so both requesters get a complete set.
- ``PARAM_REQUEST_READ`` by index, or by name when ``param_index == -1`` → one ``PARAM_VALUE`` at once; an unknown
  name or index → ``STATUSTEXT`` (the protocol has no negative reply).
- ``PARAM_SET`` → validate (type, range, the callback), apply, and *always* answer ``PARAM_VALUE`` with the value now
  in force (the new one, or the old one plus a ``STATUSTEXT`` giving the reason). A REAL32-typed set of an INT32
  parameter is accepted if the value is integral (docs/mavlink.md).
- Changes made by the vehicle (through :meth:`ParamStore.set` or :meth:`ParamServer.set`) are broadcast as
  ``PARAM_VALUE`` on the next :meth:`ParamServer.tick`; several servers (links) can share one store.

Integer encoding is PX4's bytewise one: the int32's four bytes are reinterpreted as the float ``param_value``
(:func:`encode_param_value` / :func:`decode_param_value`); the autopilot advertises
``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE``. Caveat: integers whose bytes form a *signalling* NaN
(2139095041…2143289343 and −8388607…−4194305) cannot travel through a Python float — the platform quiets the NaN
on conversion and changes the bits — so :class:`ParamStore` refuses those values for INT32 parameters.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Iterator

from pymavlink.dialects.v20 import common as mavlink

from .messages import statustext_msg

__all__ = [
    "REAL32", "INT32", "ParamSpec", "SetResult", "ParamStore", "ParamServer",
    "encode_param_value", "decode_param_value", "param_value_msg",
]

REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
INT32 = mavlink.MAV_PARAM_TYPE_INT32
_INT32_MIN, _INT32_MAX = -(2**31), 2**31 - 1
_F32 = struct.Struct("<f")
_I32 = struct.Struct("<i")
#: (bytes, signed) of the integer MAV_PARAM_TYPEs a PARAM_SET may carry bytewise.
_INT_LAYOUT = {
    mavlink.MAV_PARAM_TYPE_UINT8: (1, False), mavlink.MAV_PARAM_TYPE_INT8: (1, True),
    mavlink.MAV_PARAM_TYPE_UINT16: (2, False), mavlink.MAV_PARAM_TYPE_INT16: (2, True),
    mavlink.MAV_PARAM_TYPE_UINT32: (4, False), mavlink.MAV_PARAM_TYPE_INT32: (4, True),
}
#: Names QGC probes that we deliberately do not have (no STATUSTEXT for them; docs/mavlink.md).
_SILENT_UNKNOWN = frozenset({"_HASH_CHECK"})

Value = float | int
#: ``on_change(name, old, new)`` → None to accept, or a one-line reason to reject.
OnChange = Callable[[str, Value, Value], "str | None"]


def _to_f32(v: float) -> float:
    return _F32.unpack(_F32.pack(v))[0]


def _bound_f32(b: float) -> float:
    """A bound rounded like the values it limits (so ``max=0.1`` admits the float32 nearest 0.1)."""
    try:
        return _to_f32(float(b))
    except OverflowError:
        return float(b)


def _is_snan_pattern(i: int) -> bool:
    u = i & 0xFFFFFFFF
    return (u & 0x7F800000) == 0x7F800000 and (u & 0x007FFFFF) != 0 and not (u & 0x00400000)


def encode_param_value(value: Value, param_type: int) -> float:
    """The float to put in ``param_value``: the value itself for REAL32, the int32 bytes reinterpreted for INT32."""
    if param_type == INT32:
        return _F32.unpack(_I32.pack(int(value)))[0]
    if param_type == REAL32:
        return float(value)
    raise ValueError(f"unsupported param_type {param_type}")


def decode_param_value(param_value: float, param_type: int) -> Value:
    """Inverse of the bytewise encoding for any integer MAV_PARAM_TYPE up to 32 bits, or the float for REAL32.

    Raises
    ------
    ValueError
        For 64-bit types, which do not fit in the float field.
    """
    if param_type == REAL32:
        return float(param_value)
    layout = _INT_LAYOUT.get(param_type)
    if layout is None:
        raise ValueError(f"unsupported param_type {param_type}")
    width, signed = layout
    raw = _F32.pack(param_value)
    return int.from_bytes(raw[:width], "little", signed=signed)


@dataclass(frozen=True)
class ParamSpec:
    """A declared parameter.

    Attributes
    ----------
    name : 1–16 printable ASCII characters (PX4 style: ``MIS_TAKEOFF_ALT``).
    param_type : ``REAL32`` (9) or ``INT32`` (6).
    default : initial value.
    min, max : inclusive bounds, or None.
    unit : unit text for documentation (``"m"``, ``"m/s"``, ``""``).
    description : one line.
    on_change : optional veto callback ``(name, old, new) -> reason | None``.
    """

    name: str
    param_type: int
    default: Value
    min: float | None = None
    max: float | None = None
    unit: str = ""
    description: str = ""
    on_change: OnChange | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True)
class SetResult:
    """Outcome of a set: ``ok``, the value in force afterwards, and the reason when rejected."""

    ok: bool
    value: Value
    reason: str = ""
    changed: bool = False


class ParamStore:
    """Typed parameters with stable indices (declaration order) and change revisions.

    Parameters
    ----------
    specs : parameters to declare at once (same as calling :meth:`declare` for each).
    """

    def __init__(self, specs: Iterable[ParamSpec] = ()):
        self._specs: list[ParamSpec] = []
        self._values: list[Value] = []
        self._by_name: dict[str, Value] = {}   # the same values by name: the autopilot reads ~10 per update
        self._revisions: list[int] = []
        self._index: dict[str, int] = {}
        self._revision = 0
        for spec in specs:
            self._add(spec)

    # --- declaration --------------------------------------------------------------------------------------------
    def declare(self, name: str, param_type: int, default: Value, *, min: float | None = None,  # noqa: A002
                max: float | None = None, unit: str = "", description: str = "",  # noqa: A002
                on_change: OnChange | None = None) -> ParamSpec:
        """Declare a parameter (before any GCS has read the list: the table must not change afterwards).

        Raises
        ------
        ValueError
            Bad or duplicate name, unsupported type, ``min > max``, or a default that fails validation.
        """
        spec = ParamSpec(name, param_type, default, min, max, unit, description, on_change)
        self._add(spec)
        return spec

    def _add(self, spec: ParamSpec) -> None:
        name = spec.name
        if not (isinstance(name, str) and 1 <= len(name) <= 16 and name.isascii() and name.isprintable()):
            raise ValueError(f"parameter name {name!r}: must be 1-16 printable ASCII characters")
        if name in self._index:
            raise ValueError(f"parameter {name!r} declared twice")
        if spec.param_type not in (REAL32, INT32):
            raise ValueError(f"parameter {name!r}: param_type must be REAL32 ({REAL32}) or INT32 ({INT32})")
        if spec.min is not None and spec.max is not None and spec.min > spec.max:
            raise ValueError(f"parameter {name!r}: min {spec.min} > max {spec.max}")
        value, reason = self._coerce(spec, spec.default)
        if reason:
            raise ValueError(f"parameter {name!r}: default {spec.default!r}: {reason}")
        self._index[name] = len(self._specs)
        self._specs.append(spec)
        self._values.append(value)
        self._by_name[name] = value
        self._revisions.append(0)

    # --- lookup -------------------------------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self._specs)

    def __contains__(self, name: object) -> bool:
        return name in self._index

    def __iter__(self) -> Iterator[str]:
        return iter(self.names)

    def __getitem__(self, name: str) -> Value:
        return self._by_name[name]

    @property
    def names(self) -> tuple[str, ...]:
        """Parameter names in index order."""
        return tuple(s.name for s in self._specs)

    def index(self, name: str) -> int:
        """Index of a parameter (KeyError if unknown)."""
        return self._index[name]

    def spec(self, key: str | int) -> ParamSpec:
        """The declaration of a parameter, by name or index."""
        return self._specs[self._index[key] if isinstance(key, str) else key]

    def get(self, key: str | int) -> Value:
        """Current value, by name or index (REAL32 values are float32-rounded, INT32 values are ints)."""
        return self._values[self._index[key] if isinstance(key, str) else key]

    @property
    def revision(self) -> int:
        """Incremented on every change of any value."""
        return self._revision

    def revision_of(self, index: int) -> int:
        """The store revision at which parameter ``index`` last changed (0 = never)."""
        return self._revisions[index]

    # --- change -------------------------------------------------------------------------------------------------
    @staticmethod
    def _coerce(spec: ParamSpec, value: Any) -> tuple[Value, str]:
        """(value as stored, "") or (None, reason)."""
        if isinstance(value, bool):
            value = int(value)
        if not isinstance(value, (int, float)):
            return 0, f"expected a number, got {type(value).__name__}"
        if spec.param_type == INT32:
            if isinstance(value, float):
                if not value.is_integer():
                    return 0, f"{value!r} is not an integer"
                value = int(value)
            if not _INT32_MIN <= value <= _INT32_MAX:
                return 0, f"{value} outside int32"
            if _is_snan_pattern(value):
                return 0, f"{value} cannot be encoded bytewise"
            v: Value = value
            lo, hi = spec.min, spec.max
        else:
            f = float(value)
            try:
                v = _to_f32(f)
            except OverflowError:
                v = math.inf
            if not math.isfinite(v):
                return 0, f"{value!r} is not a finite float32"
            lo = None if spec.min is None else _bound_f32(spec.min)
            hi = None if spec.max is None else _bound_f32(spec.max)
        unit = f" {spec.unit}" if spec.unit else ""
        if lo is not None and v < lo:
            return 0, f"{v} below min {spec.min}{unit}"
        if hi is not None and v > hi:
            return 0, f"{v} above max {spec.max}{unit}"
        return v, ""

    def check(self, name: str, value: Any) -> SetResult:
        """What :meth:`set` would do, without the callback and without applying."""
        i = self._index[name]
        v, reason = self._coerce(self._specs[i], value)
        if reason:
            return SetResult(False, self._values[i], reason)
        return SetResult(True, v, "", v != self._values[i])

    def set(self, name: str, value: Any) -> SetResult:
        """Validate and apply a new value (type, range, then the spec's ``on_change`` veto).

        Raises
        ------
        KeyError
            Unknown name. Exceptions raised by an ``on_change`` callback propagate.
        """
        i = self._index[name]
        spec = self._specs[i]
        old = self._values[i]
        v, reason = self._coerce(spec, value)
        if reason:
            return SetResult(False, old, reason)
        if v == old:
            return SetResult(True, old)
        if spec.on_change is not None:
            veto = spec.on_change(name, old, v)
            if veto:
                return SetResult(False, old, str(veto))
        self._values[i] = v
        self._by_name[self._specs[i].name] = v
        self._revision += 1
        self._revisions[i] = self._revision
        return SetResult(True, v, "", True)


def param_value_msg(store: ParamStore, index: int) -> mavlink.MAVLink_param_value_message:
    """``PARAM_VALUE`` for parameter ``index`` (bytewise-encoded if INT32)."""
    spec = store.spec(index)
    return mavlink.MAVLink_param_value_message(
        spec.name.encode("ascii"), encode_param_value(store.get(index), spec.param_type), spec.param_type,
        len(store), index)


def _param_id(msg: Any) -> str:
    pid = msg.param_id
    if isinstance(pid, (bytes, bytearray)):
        pid = bytes(pid).split(b"\x00", 1)[0].decode("ascii", "replace")
    return pid.split("\x00", 1)[0]


class ParamServer:
    """Parameter protocol state machine over a :class:`ParamStore` (see module docstring).

    Parameters
    ----------
    store : the parameters (may be shared by several servers, one per link).
    sysid, compid : our address; requests must target it or 0.
    rate_hz : pace of the ``PARAM_REQUEST_LIST`` stream (messages per second).
    burst : most stream messages per :meth:`tick`, so a late tick does not flood the link.
    """

    def __init__(self, store: ParamStore, sysid: int = 1, compid: int = 1, *, rate_hz: float = 100.0,
                 burst: int = 10):
        if rate_hz <= 0 or burst < 1:
            raise ValueError("rate_hz must be > 0 and burst >= 1")
        self.store = store
        self.sysid = sysid
        self.compid = compid
        self.period_s = 1.0 / float(rate_hz)
        self.burst = int(burst)
        self._pending: list[bool] = [False] * len(store)
        self._n_pending = 0
        self._cursor = 0
        self._next_due_s = -math.inf
        self._announced: list[int] = [store.revision_of(i) for i in range(len(store))]
        self._seen_revision = store.revision

    @property
    def streaming(self) -> bool:
        """True while a ``PARAM_REQUEST_LIST`` stream is unfinished."""
        return self._n_pending > 0

    def handle(self, msg: Any, now_s: float) -> list:
        """Process one received message; returns the messages to send (non-parameter messages are ignored)."""
        kind = msg.get_type()
        if kind not in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
            return []
        if getattr(msg, "target_system", 0) not in (0, self.sysid) or \
                getattr(msg, "target_component", 0) not in (0, self.compid):
            return []
        self._sync_size()
        if kind == "PARAM_REQUEST_LIST":
            return self._on_request_list(now_s)
        if kind == "PARAM_REQUEST_READ":
            return self._on_request_read(msg)
        return self._on_set(msg)

    def tick(self, now_s: float) -> list:
        """Broadcast values changed by the vehicle and send the stream messages that are due."""
        self._sync_size()
        out = self._changes()
        n = 0
        while self._n_pending and n < self.burst and self._next_due_s <= now_s:
            i = self._next_pending()
            out.append(param_value_msg(self.store, i))
            self._pending[i] = False
            self._n_pending -= 1
            self._cursor = (i + 1) % len(self._pending)
            self._next_due_s += self.period_s
            n += 1
        if self._n_pending and self._next_due_s <= now_s:
            self._next_due_s = now_s + self.period_s  # capped by burst: drop the debt, don't flood later
        return out

    def set(self, name: str, value: Any) -> tuple[SetResult, list]:
        """Change a parameter from the vehicle side; returns the result and the ``PARAM_VALUE`` broadcast."""
        result = self.store.set(name, value)
        return result, self._changes()

    # --- internals ----------------------------------------------------------------------------------------------
    def _sync_size(self) -> None:
        grow = len(self.store) - len(self._pending)
        if grow > 0:  # parameters declared after start-up (discouraged by the protocol, tolerated)
            self._pending += [False] * grow
            self._announced += [self.store.revision_of(i) for i in range(len(self._announced), len(self.store))]

    def _next_pending(self) -> int:
        n = len(self._pending)
        for k in range(n):
            i = (self._cursor + k) % n
            if self._pending[i]:
                return i
        raise AssertionError("no pending parameter")  # pragma: no cover - guarded by _n_pending

    def _changes(self) -> list:
        store = self.store
        if store.revision == self._seen_revision:
            return []
        out = []
        for i in range(len(store)):
            rev = store.revision_of(i)
            if rev != self._announced[i]:
                self._announced[i] = rev
                out.append(param_value_msg(store, i))
        self._seen_revision = store.revision
        return out

    def _on_request_list(self, now_s: float) -> list:
        if not len(self.store):
            return []  # a component without parameters ignores the request (devguide)
        if not self._n_pending:
            self._cursor = 0
            self._next_due_s = now_s
        self._pending = [True] * len(self.store)
        self._n_pending = len(self.store)
        return self.tick(now_s)

    def _on_request_read(self, msg: Any) -> list:
        index = int(msg.param_index)
        if index >= 0:
            if index >= len(self.store):
                return [statustext_msg(f"Param index {index} out of range ({len(self.store)})")]
            return [param_value_msg(self.store, index)]
        name = _param_id(msg)
        if name not in self.store:
            return [] if name in _SILENT_UNKNOWN else [statustext_msg(f"Unknown parameter {name}")]
        return [param_value_msg(self.store, self.store.index(name))]

    def _on_set(self, msg: Any) -> list:
        name = _param_id(msg)
        if name not in self.store:
            return [statustext_msg(f"Unknown parameter {name}")]
        index = self.store.index(name)
        ptype = int(msg.param_type)
        try:
            value = decode_param_value(float(msg.param_value), ptype)
        except (ValueError, OverflowError, struct.error):
            result = SetResult(False, self.store.get(index), f"param_type {ptype} not supported")
        else:
            result = self.store.set(name, value)
        out = self._changes()  # PARAM_VALUE for this and any parameter a callback changed
        if not any(m.param_index == index for m in out):
            out.append(param_value_msg(self.store, index))
        if not result.ok:
            out.append(statustext_msg(f"{name}: {result.reason}"))
        return out
