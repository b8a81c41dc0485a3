"""TOML configuration -> frozen dataclasses, with every key checked.

Rules of this module:

* Every setting has exactly one home: a field of a frozen dataclass below, with
  its default, its allowed values and a one-line description in the field's
  metadata.  ``docs/config.md`` documents the same keys; a test checks that the
  two agree, and that ``configs/default.toml`` spells out these defaults.
* Layers, lowest first: the dataclass defaults, the device's profile
  (``configs/profiles/NAME.toml``, or the one ``quirks`` matches when
  ``profile = "auto"``), then the keys in the ``[[device]]`` table itself.
* An unknown key, a value of the wrong type or outside its allowed values raises
  ``ConfigError`` naming the file, the dotted key (``device[0].filter.beta``)
  and what was expected.  Nothing is silently dropped or coerced (an int is
  accepted where a float is expected, nothing else).

Call order: ``load_config(path)`` once at start (and on SIGHUP); then, when a
device connects, ``DeviceConfig.settings_for(info)`` gives the ``PointerSettings``
for that device (it differs from ``DeviceConfig.pointer`` only for
``profile = "auto"``, which needs the device's name and ids).
"""

from __future__ import annotations

import dataclasses
import math
import os
import site
import sys
import sysconfig
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

from arcball_hid.errors import ConfigError, SourceError
from arcball_hid.paths import parse_hostport
from arcball_hid.config import quirks
from arcball_hid.pointer.settings import (
    AXIS_SETS,
    DRAG_MODES,
    ENCODER_FRAMES,
    ConstraintSettings,
    DragSettings,
    EncoderSettings,
    FilterSettings,
    PointerSettings,
    setting,
)
from arcball_hid.reports import DeviceInfo
from arcball_hid.sources import open_source


def _shipped_config_dir() -> Path:
    """Where the shipped configuration lives: ``configs/`` beside the package in a
    source tree or editable install, else ``<prefix>/share/arcball-hid`` where a
    wheel puts it (pyproject's data-files)."""
    source_tree = Path(__file__).resolve().parents[2] / "configs"
    if source_tree.is_dir():
        return source_tree
    # A venv or system install puts data-files under sys.prefix; `pip install --user` under the user base.
    for base in (sys.prefix, sysconfig.get_path("data"), site.getuserbase()):
        installed = Path(base) / "share" / "arcball-hid"
        if installed.is_dir():
            return installed
    return source_tree


CONFIG_DIR = _shipped_config_dir()
DEFAULT_CONFIG = CONFIG_DIR / "default.toml"
BUILTIN_PROFILE_DIR = CONFIG_DIR / "profiles"

LOG_LEVELS = ("debug", "info", "warning", "error")


# ---------------------------------------------------------------- daemon


@dataclass(frozen=True, slots=True)
class DaemonConfig:
    """``[daemon]``: the service itself (see docs/config.md)."""

    socket: str = setting("", "Unix socket path; \"\" = $ARCBALL_HID_SOCKET or $XDG_RUNTIME_DIR/arcball-hid.sock")
    socket_mode: int = setting(0o600, "permission bits of the socket file", min=0, max=0o777)
    socket_group: str = setting("", "group that owns the socket (\"\" = the user's own)")
    tcp: str = setting("", "optional TCP listener \"host:port\" (\"\" = off)")
    tcp_allow_remote: bool = setting(False, "allow a TCP host other than loopback")
    state_file: str = setting("", "orientation state file; \"\" = $XDG_STATE_HOME/arcball-hid/state.json")
    state_interval_ms: int = setting(100, "how often the state file is written while orientation changes",
                                      min=1, max=60_000)
    max_line_bytes: int = setting(65536, "longest client line accepted before the connection is closed",
                                   min=64, max=1 << 24)
    log_level: str = setting("info", "stderr log level", choices=LOG_LEVELS)
    profile_dirs: tuple[str, ...] = setting((), "extra directories searched for profiles before the built-in ones")

    def __post_init__(self) -> None:
        if self.tcp:
            try:
                host, _port = parse_hostport(self.tcp)
            except ValueError:
                raise ValueError("tcp: expected \"host:port\" with a port 1..65535, e.g. \"127.0.0.1:7878\"") from None
            if not self.tcp_allow_remote and host not in ("127.0.0.1", "::1", "localhost"):
                raise ValueError("tcp: host must be 127.0.0.1, ::1 or localhost unless tcp_allow_remote = true")


# ---------------------------------------------------------------- devices and the whole file


@dataclass(frozen=True, slots=True)
class DeviceConfig:
    """One ``[[device]]``: which device, its name on the socket, and its pointer settings."""

    name: str
    url: str
    profile: str = "auto"
    pointer: PointerSettings = field(default_factory=PointerSettings)
    #: the device table's own pointer keys, kept to re-layer them over a matched profile
    overrides: Mapping[str, Any] = field(default_factory=dict, compare=False, repr=False)
    source_path: str = field(default="", compare=False, repr=False)
    index: int = field(default=0, compare=False, repr=False)
    profile_dirs: tuple[str, ...] = field(default=(), compare=False, repr=False)

    def settings_for(self, info: DeviceInfo | None) -> PointerSettings:
        """The settings for the device that connected: for ``profile = "auto"`` the
        profile ``quirks`` matches on ``info`` (vid/pid/name) with this device's keys on top.

        May raise ConfigError when the matched profile file is broken.
        """
        if self.profile != "auto" or info is None:
            return self.pointer
        name = quirks.match_profile(info, read_matches(profile_dirs(self.profile_dirs)))
        if name is None:
            return self.pointer
        base = load_profile(name, self.profile_dirs)
        return _layer_pointer(base, self.overrides, self.source_path, f"device[{self.index}]")


@dataclass(frozen=True, slots=True)
class Config:
    """The whole configuration file."""

    daemon: DaemonConfig = field(default_factory=DaemonConfig)
    devices: tuple[DeviceConfig, ...] = ()
    path: str = field(default="", compare=False)


# ---------------------------------------------------------------- the checked parser


def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return f"array of {_type_name(args[0])}"
        return f"array of {len(args)} numbers"
    if dataclasses.is_dataclass(tp):
        return "table"
    return {bool: "boolean", int: "integer", float: "number", str: "string"}.get(tp, str(tp))


def _bound(x: float) -> str:
    """A range bound as a person writes it: 16,777,216 rather than 1.67772e+07."""
    return f"{int(x):,}" if float(x).is_integer() and abs(x) < 1e15 else f"{x:g}"


def _check_scalar(value: Any, tp: Any, meta: Mapping[str, Any], where: str, path: str) -> Any:
    def fail(expected: str) -> ConfigError:
        return ConfigError(f"got {value!r}, expected {expected}", path=path, key=where)

    if tp is bool:
        if not isinstance(value, bool):
            raise fail("true or false")
    elif tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise fail("an integer")
    elif tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise fail("a number")
        value = float(value)
        if not math.isfinite(value):
            raise fail("a finite number")
    elif tp is str:
        if not isinstance(value, str):
            raise fail("a string")
    choices = meta.get("choices")
    if choices is not None and value not in choices:
        raise fail("one of " + ", ".join(repr(c) for c in choices))
    low, high = meta.get("min"), meta.get("max")
    if low is not None and (value < low or (meta.get("min_exclusive") and value == low)):
        raise fail(f"a value {'>' if meta.get('min_exclusive') else '>='} {_bound(low)}"
                   + (f" and <= {_bound(high)}" if high is not None else ""))
    if high is not None and value > high:
        raise fail(f"a value <= {_bound(high)}" + (f" and >= {_bound(low)}" if low is not None else ""))
    return value


def _check_vector(value: Any, n: int, meta: Mapping[str, Any], where: str, path: str) -> tuple[float, ...]:
    if (not isinstance(value, list) or len(value) != n
            or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value)):
        raise ConfigError(f"got {value!r}, expected an array of {n} numbers", path=path, key=where)
    vec = tuple(float(v) for v in value)
    norm = math.sqrt(sum(v * v for v in vec))
    if not math.isfinite(norm) or norm == 0.0:
        raise ConfigError(f"got {value!r}, expected a non-zero finite vector", path=path, key=where)
    if meta.get("unit"):
        vec = tuple(v / norm for v in vec)  # axes and quaternions are directions: normalize once here
    return vec


def _check_value(value: Any, tp: Any, meta: Mapping[str, Any], where: str, path: str) -> Any:
    origin = typing.get_origin(tp)
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            item = args[0]
            if not isinstance(value, list):
                raise ConfigError(f"got {value!r}, expected an array", path=path, key=where)
            if dataclasses.is_dataclass(item):
                return tuple(_build(item, v, path, f"{where}[{i}]") for i, v in enumerate(value))
            if typing.get_origin(item) is tuple:
                n = len(typing.get_args(item))
                if not value:
                    raise ConfigError("got [], expected at least one axis", path=path, key=where)
                return tuple(_check_vector(v, n, {"unit": True}, f"{where}[{i}]", path)
                             for i, v in enumerate(value))
            return tuple(_check_scalar(v, item, meta, f"{where}[{i}]", path) for i, v in enumerate(value))
        return _check_vector(value, len(args), meta, where, path)
    if dataclasses.is_dataclass(tp):
        return _build(tp, value, path, where)
    return _check_scalar(value, tp, meta, where, path)


def _build(cls: type, table: Any, path: str, where: str, base: Any = None) -> Any:
    """Make ``cls`` from a TOML table, on top of ``base`` (an instance) or the defaults."""
    if not isinstance(table, dict):
        raise ConfigError(f"got {table!r}, expected a table", path=path, key=where)
    hints = typing.get_type_hints(cls)
    known = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(table) - set(known))
    if unknown:
        key = f"{where}.{unknown[0]}" if where else unknown[0]
        raise ConfigError(f"unknown key (allowed: {', '.join(known)})", path=path, key=key)
    values: dict[str, Any] = {}
    for name, value in table.items():
        sub = f"{where}.{name}" if where else name
        tp = hints[name]
        if dataclasses.is_dataclass(tp):
            inner_base = getattr(base, name) if base is not None else None
            values[name] = _build(tp, value, path, sub, inner_base)
        else:
            values[name] = _check_value(value, tp, known[name].metadata, sub, path)
    try:
        if base is not None:
            return dataclasses.replace(base, **values)
        return cls(**values)
    except ValueError as exc:
        key, _, msg = str(exc).partition(": ")
        raise ConfigError(msg or str(exc), path=path, key=f"{where}.{key}" if where else key) from None


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError("file not found", path=str(path)) from None
    except OSError as exc:
        raise ConfigError(f"cannot read ({exc.strerror})", path=str(path)) from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"not valid TOML ({exc})", path=str(path)) from None
    except UnicodeDecodeError as exc:  # tomllib decodes first and lets this through
        raise ConfigError(f"not valid UTF-8 (byte {exc.start}), as TOML must be", path=str(path)) from None


def _layer_pointer(base: PointerSettings, table: Mapping[str, Any], path: str, where: str) -> PointerSettings:
    return _build(PointerSettings, dict(table), path, where, base)


# ---------------------------------------------------------------- profiles


def profile_dirs(extra: tuple[str, ...] = ()) -> tuple[Path, ...]:
    """Profile search path: the config's ``profile_dirs``, the user's, then the built-in ones."""
    dirs = [Path(os.path.expanduser(d)) for d in extra]
    xdg = os.environ.get("XDG_CONFIG_HOME") or os.path.expanduser("~/.config")
    dirs.append(Path(xdg) / "arcball-hid" / "profiles")
    dirs.append(BUILTIN_PROFILE_DIR)
    return tuple(dirs)


def find_profile(name: str, extra: tuple[str, ...] = ()) -> Path:
    """Path of profile ``name``; raises ConfigError listing the profiles that exist."""
    for d in profile_dirs(extra):
        candidate = d / f"{name}.toml"
        if candidate.is_file():
            return candidate
    known = sorted({p.stem for d in profile_dirs(extra) if d.is_dir() for p in d.glob("*.toml")})
    raise ConfigError(f"unknown profile {name!r} (allowed: auto, {', '.join(known)})", key="profile")


PROFILE_KEYS = ("description", "match", "pointer")


def read_profile_file(path: Path) -> dict[str, Any]:
    """The raw tables of a profile file, with its top-level keys checked."""
    data = _read_toml(path)
    unknown = sorted(set(data) - set(PROFILE_KEYS))
    if unknown:
        raise ConfigError(f"unknown key (allowed: {', '.join(PROFILE_KEYS)})", path=str(path), key=unknown[0])
    return data


def read_matches(dirs: Iterable[Path]) -> list[quirks.ProfileMatch]:
    """Every ``[match]`` table in the profile directories, in search order (first name wins)."""
    seen: set[str] = set()
    matches = []
    for d in dirs:
        if not d.is_dir():
            continue
        for path in sorted(d.glob("*.toml")):
            if path.stem in seen:
                continue
            seen.add(path.stem)
            data = read_profile_file(path)
            if "match" in data:
                matches.append(quirks.ProfileMatch.from_table(path.stem, data["match"], str(path)))
    return matches


def load_profile(name: str, extra: tuple[str, ...] = ()) -> PointerSettings:
    """The PointerSettings of profile ``name`` (defaults with its ``[pointer]`` on top)."""
    path = find_profile(name, extra)
    data = read_profile_file(path)
    return _layer_pointer(PointerSettings(), data.get("pointer", {}), str(path), "pointer")


# ---------------------------------------------------------------- the entry point

TOP_KEYS = ("daemon", "device")
DEVICE_KEYS = ("name", "url", "profile")


def load_config(path: str | os.PathLike[str] | None = None) -> Config:
    """Read and check a config file.  ``None`` = the built-in ``configs/default.toml``.

    Raises ConfigError (file, dotted key, what was expected) for anything wrong.
    """
    if path is None:
        if not DEFAULT_CONFIG.is_file():  # installed without the configs/ tree: the dataclass defaults
            return Config()
        path = DEFAULT_CONFIG
    path = Path(path)
    return config_from_dict(_read_toml(path), str(path))


def _check_url(url: str, path: str, key: str) -> None:
    """A malformed device URL is a config error (exit 2), not a device that never
    opens: build the source (which parses the URL and opens nothing) and discard it."""
    try:
        open_source(url)
    except SourceError as exc:
        raise ConfigError(str(exc), path=path, key=key) from None


def config_from_dict(data: Mapping[str, Any], path: str = "<config>") -> Config:
    """Check an already-parsed TOML document (``load_config`` without the file)."""
    unknown = sorted(set(data) - set(TOP_KEYS))
    if unknown:
        raise ConfigError(f"unknown key (allowed: {', '.join(TOP_KEYS)})", path=path, key=unknown[0])
    daemon = _build(DaemonConfig, data.get("daemon", {}), path, "daemon")
    tables = data.get("device", [])
    if not isinstance(tables, list):
        raise ConfigError("expected [[device]] tables", path=path, key="device")
    devices = []
    names: set[str] = set()
    for i, table in enumerate(tables):
        where = f"device[{i}]"
        if not isinstance(table, dict):
            raise ConfigError("expected a table", path=path, key=where)
        table = dict(table)
        ident: dict[str, str] = {}
        for key in DEVICE_KEYS:
            if key in table:
                value = table.pop(key)
                if not isinstance(value, str) or (key != "profile" and not value):
                    raise ConfigError(f"got {value!r}, expected a non-empty string", path=path,
                                      key=f"{where}.{key}")
                ident[key] = value
        if "url" not in ident:
            raise ConfigError("missing key (expected a device URL such as \"sim\" or "
                              "\"serial:/dev/ttyACM0\")", path=path, key=f"{where}.url")
        _check_url(ident["url"], path, f"{where}.url")
        name = ident.get("name", f"device{i}")
        if name in names:
            raise ConfigError(f"duplicate device name {name!r} (names must be unique)", path=path,
                              key=f"{where}.name")
        names.add(name)
        profile = ident.get("profile", "auto")
        allowed_pointer = {f.name for f in dataclasses.fields(PointerSettings)}
        unknown = sorted(set(table) - allowed_pointer)
        if unknown:
            raise ConfigError(f"unknown key (allowed: {', '.join(DEVICE_KEYS + tuple(allowed_pointer))})",
                              path=path, key=f"{where}.{unknown[0]}")
        if profile == "auto":
            base = PointerSettings()
        else:
            try:
                base = load_profile(profile, daemon.profile_dirs)
            except ConfigError as exc:
                if exc.path is None:  # the profile does not exist: point at this file's key
                    raise ConfigError(str(exc).partition(": ")[2], path=path, key=f"{where}.profile") from None
                raise
        pointer = _layer_pointer(base, table, path, where)
        devices.append(DeviceConfig(name=name, url=ident["url"], profile=profile, pointer=pointer,
                                    overrides=table, source_path=path, index=i,
                                    profile_dirs=daemon.profile_dirs))
    return Config(daemon=daemon, devices=tuple(devices), path=path)


def settings_docs(cls: type = PointerSettings, prefix: str = "") -> list[tuple[str, str, Any, str]]:
    """(dotted key, type, default, description) for every key of ``cls``, for docs and their test."""
    rows = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        key = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(tp):
            rows.extend(settings_docs(tp, key + "."))
            continue
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        if f.name == "encoder":
            rows.extend(settings_docs(EncoderSettings, key + "[]."))
            continue
        rows.append((key, _type_name(tp), default, f.metadata.get("doc", "")))
    return rows
