"""The units that flow between pipeline stages, as frozen slotted dataclasses.

The order of flow, and which module makes each:

    source (sources/*)          -> DeviceInfo once per connection, RawReport per input report
    decoder (hidspec/decode.py) -> PointerReport per RawReport (fields named as in the HID spec)
    pointer stage (pipeline.py) -> Orientation per PointerReport that changed anything

Time is always ``t_us``: integer microseconds, from the device where it stamps
its reports (serial firmware) or from the I/O edge's ``time.monotonic_ns()``.
No stage reads the clock itself.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TypeVar

T = TypeVar("T")


def fast_constructor(cls: type[T]) -> Callable[..., T]:
    """A constructor for the frozen slotted dataclass ``cls`` that sets its slots directly.

    A frozen dataclass's ``__init__`` assigns through ``object.__setattr__``, field by
    field (1.8 us for a five-field report); the hot path makes a few such objects for
    every report, at up to 8 kHz.  The function returned takes the same arguments as
    ``cls`` (same names, order and defaults) and builds an equal object at about half
    the cost.  Only for classes without ``__post_init__`` or default factories (checked).
    The HID decoder does the same for ``PointerReport`` inline, in the code it generates per
    report ID (``hidspec/decode.py``), which saves this function's own call too.
    """
    fields = dataclasses.fields(cls)  # type: ignore[arg-type]
    if hasattr(cls, "__post_init__") or any(f.default_factory is not dataclasses.MISSING for f in fields):
        raise TypeError(f"{cls.__name__}: fast_constructor needs plain fields and no __post_init__")
    if set(getattr(cls, "__slots__", ())) != {f.name for f in fields}:
        raise TypeError(f"{cls.__name__}: fast_constructor needs slots=True")
    namespace: dict[str, Any] = {"_new": object.__new__, "_cls": cls}
    params, body = [], []
    for i, f in enumerate(fields):
        namespace[f"_set{i}"] = cls.__dict__[f.name].__set__
        if f.default is dataclasses.MISSING:
            params.append(f.name)
        else:
            namespace[f"_default{i}"] = f.default
            params.append(f"{f.name}=_default{i}")
        body.append(f"    _set{i}(r, {f.name})\n")
    source = f"def make({', '.join(params)}):\n    r = _new(_cls)\n{''.join(body)}    return r\n"
    exec(source, namespace)  # noqa: S102 - code built above from the class's own field names
    make = namespace["make"]
    make.__name__ = make.__qualname__ = f"make_{cls.__name__}"
    return make


@dataclass(frozen=True, slots=True)
class DeviceInfo:
    """What a source knows about the device it opened (hid-recorder's R:, N:, I:, P: lines)."""

    name: str
    report_descriptor: bytes
    bus: int = 0x03  # BUS_USB, as in linux/input.h
    vendor_id: int = 0
    product_id: int = 0
    phys: str = ""
    serial: str = ""


@dataclass(frozen=True, slots=True)
class RawReport:
    """One HID input report, exactly as the device sent it.

    ``data`` includes the leading report-ID byte when the descriptor uses report IDs.
    ``device`` is the index of the device within a multi-device recording (``D:``).
    ``lost_before``: reports the transport found missing just before this one (a
    sequence gap; serial only); ``late``: the transport got it after a later one (a
    reordered serial frame), so its loss was counted first and then given back.
    """

    t_us: int
    data: bytes
    device: int = 0
    lost_before: int = 0
    late: bool = False


@dataclass(frozen=True, slots=True)
class AxisInfo:
    """One decoded axis and what the descriptor says about it (set once per device)."""

    name: str  # "dx", "dy", "wheel", "hwheel", "x", "y", or "dial0", "dial1", ...
    relative: bool
    logical_min: int
    logical_max: int
    wrap: bool = False  # HID Main item Wrap flag: the value rolls over at the logical range
    physical_min: int = 0
    physical_max: int = 0
    resolution_multiplier: int = 1  # high-resolution wheels: units per detent


@dataclass(frozen=True, slots=True)
class PointerReport:
    """One decoded input report.  ``None`` means the device has no such field.

    ``dx``/``dy``/``wheel``/``hwheel`` are relative counts (the wheels in the units
    the descriptor declares); ``x``/``y`` are absolute logical values; ``dials``
    are further encoder values (relative or absolute, see the device's AxisInfo).
    ``buttons`` is the sorted tuple of pressed button numbers (HID Button usage, 1-based).
    ``lost_before`` and ``late`` are the RawReport's (see there).
    """

    t_us: int
    device: int = 0
    buttons: tuple[int, ...] = ()
    dx: int | None = None
    dy: int | None = None
    wheel: int | None = None
    hwheel: int | None = None
    x: int | None = None
    y: int | None = None
    dials: tuple[int, ...] = field(default=())
    lost_before: int = 0
    late: bool = False


@dataclass(frozen=True, slots=True)
class Orientation:
    """What the pointer stage publishes: one device's orientation at one instant.

    ``q`` is a unit quaternion ``(w, x, y, z)`` in the view frame (x right, y up,
    z toward the viewer).  ``arc`` is the rubber-band arc ``(p0, p1)`` of the drag
    in progress (ball points), ``axis`` the constraint axis in effect (view frame),
    both ``None`` when not dragging / unconstrained.  ``axes`` is the armed
    constraint's axis set (view frame) and ``hover`` the axis a drag starting
    now would take (the paper's highlighted arc), both ``None`` when no
    constraint is armed.
    """

    t_us: int
    device: str
    q: tuple[float, float, float, float]
    dragging: bool = False
    arc: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
    axis: tuple[float, float, float] | None = None
    axes: tuple[tuple[float, float, float], ...] | None = None
    hover: tuple[float, float, float] | None = None


@dataclass(frozen=True, slots=True)
class Controls:
    """A device's buttons and the relative wheel/dial counts of one report, beside its orientation.

    The runner hands these to the outputs that want them (``Output.offer_controls``;
    the spnav output makes button and translation events of them) when the set of
    pressed buttons changed or a wheel or relative dial moved, and once per
    connection of the device (``new_time_base``).  ``buttons`` is the
    sorted tuple of pressed button numbers (1-based, as in ``PointerReport``);
    ``axes`` the ``(name, counts)`` of each relative ``wheel``/``hwheel``/``dialN``
    that moved in this report.
    """

    t_us: int
    device: str
    buttons: tuple[int, ...] = ()
    axes: tuple[tuple[str, int], ...] = ()
    #: the device (re)connected: its report times start again from a new base (a firmware's
    #: clock restarts), so a time before the last one is not time going back
    new_time_base: bool = False


# The hot path's constructors (see fast_constructor): one per report and per orientation.
make_raw_report = fast_constructor(RawReport)
make_orientation = fast_constructor(Orientation)
