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

from arcball_hid.errors import ConfigError, OutputError, SourceError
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
from arcball_hid.outputs import SCHEMES as OUTPUT_SCHEMES, open_output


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
CONTROL_MODES = ("owner", "group", "anyone")  # the same tuple as service.server.CONTROL_MODES (a test checks)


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
    event_loop: str = setting("auto", "asyncio event loop: auto = uvloop when installed, else the standard one; "
                              "asyncio; uvloop", choices=("auto", "asyncio", "uvloop"))
    profile_dirs: tuple[str, ...] = setting((), "extra directories searched for profiles before the built-in ones")
    control: str = setting("owner", "who may send commands that change state (set, reset) on the Unix socket: "
                                    "the daemon's user and root, also the socket's group, or anyone who can connect",
                           choices=CONTROL_MODES)
    tcp_control: bool = setting(False, "TCP clients may change state too (TCP has no peer credentials: "
                                       "false = read-only)")
    max_clients: int = setting(256, "clients connected at once, per socket (more are refused)", min=1, max=65536)
    commands_per_turn: int = setting(32, "commands of one client answered before the daemon serves the others "
                                         "and the devices", min=1, max=10_000)
    serve_us_per_turn: int = setting(500, "microseconds spent answering commands per loop iteration, all clients "
                                          "together, before the devices run again", min=50, max=100_000)
    command_rate: float = setting(2000.0, "commands per second per client (a faster client is slowed to this)",
                                  min=1.0, max=1e7)
    command_burst: int = setting(500, "commands a client may send at once before command_rate applies",
                                 min=1, max=1_000_000)
    subscribe_rate: float = setting(10.0, "subscribes per second per client (more are refused: rate_limited)",
                                    min=0.01, max=1e6)
    subscribe_burst: int = setting(20, "subscribes a client may send at once before subscribe_rate applies",
                                   min=1, max=1_000_000)
    client_budget_bytes: int = setting(1 << 20, "output waiting for one client before it is disconnected",
                                       min=1 << 17, max=1 << 30)

    def __post_init__(self) -> None:
        if self.tcp:
            try:
                host, _port = parse_hostport(self.tcp)
            except ValueError:
                raise ValueError("tcp: expected \"host:port\" with a port 1..65535, e.g. \"127.0.0.1:7878\"") from None
            if not self.tcp_allow_remote and host not in ("127.0.0.1", "::1", "localhost"):
                raise ValueError("tcp: host must be 127.0.0.1, ::1 or localhost unless tcp_allow_remote = true")


# ---------------------------------------------------------------- spnav


SPNAV_AXES = ("", "x", "y", "z", "-x", "-y", "-z")  # view-frame translation axes (spnav_motion)


@dataclass(frozen=True, slots=True)
class SpnavConfig:
    """``[spnav]``: the spacenavd-compatible socket for libspnav programs (docs/spnav.md)."""

    enabled: bool = setting(False, "serve spacenavd's protocol (also `arcball-hid run --spnav`)")
    socket: str = setting("", "socket path; \"\" = $XDG_RUNTIME_DIR/spnav.sock (the classic one is "
                          "/var/run/spnav.sock)")
    socket_mode: int = setting(0o600, "permission bits of the socket file (spacenavd's is 0o777)",
                               min=0, max=0o777)
    device: str = setting("", "the device whose motion the socket sends; \"\" = the first device")
    full_scale: float = setting(350.0, "the value sent at full_scale_dps (real devices give about 350)",
                                min=1.0, max=1e6)
    full_scale_dps: float = setting(180.0, "angular speed (degrees/s) that reaches full_scale",
                                    min=0.0, max=1e6, min_exclusive=True)
    stop_ms: int = setting(50, "a zero motion event after this long without motion", min=1, max=60_000)
    wheel: str = setting("", "translation axis the wheel drives (x, y, z, -x, -y, -z; \"\" = none)",
                         choices=SPNAV_AXES)
    hwheel: str = setting("", "translation axis the horizontal wheel drives", choices=SPNAV_AXES)
    dials: tuple[str, ...] = setting((), "translation axis of each relative dial (dial0, dial1, ...)",
                                     choices=SPNAV_AXES)
    translate_gain: float = setting(50.0, "translation (value x ms) per wheel or dial count",
                                    min=-1e6, max=1e6)
    max_events: int = setting(256, "events kept for a client that does not read (motion is merged)",
                              min=2, max=65536)


# ---------------------------------------------------------------- the web endpoint

LOOPBACK_HOSTS = ("127.0.0.1", "::1", "localhost")
WEB_DEFAULT_HOST = "127.0.0.1"


def parse_listen(text: str) -> tuple[str, int]:
    """``"[HOST:]PORT"`` -> (host, port); the host defaults to 127.0.0.1, port 0 = any free one.
    Raises ValueError saying what was expected."""
    if text.isascii() and text.isdigit():
        text = f"{WEB_DEFAULT_HOST}:{text}"
    host, sep, port = text.rpartition(":")
    host = host.strip("[]") or WEB_DEFAULT_HOST
    if not sep or not (port.isascii() and port.isdigit()) or not 0 <= int(port) < 65536:
        raise ValueError(f"expected [HOST:]PORT with a port 0..65535 (e.g. 8765 or 127.0.0.1:8765), got {text!r}")
    return host, int(port)


def _check_origin(origin: str) -> None:
    scheme, sep, rest = origin.partition("://")
    if scheme not in ("http", "https") or not sep or not rest or "/" in rest or "*" in rest:
        raise ValueError(f"allowed_origins: expected origins like \"https://app.example\" or "
                         f"\"http://localhost:3000\" (scheme://host[:port], no path, no wildcard), got {origin!r}")


@dataclass(frozen=True, slots=True)
class WebConfig:
    """``[web]``: the viewer page's HTTP + WebSocket endpoint (see docs/web.md)."""

    listen: str = setting("", "serve the viewer page and the WebSocket on \"[host:]port\" (host defaults to "
                          "127.0.0.1; a host other than loopback only when named; \"\" = off)")
    allowed_origins: tuple[str, ...] = setting((), "page origins, besides the endpoint's own, that may open the "
                                               "WebSocket (e.g. \"https://app.example\")")
    allow_control: bool = setting(False, "let WebSocket clients send set and reset (read-only otherwise)")
    device: str = setting("web", "name of the page's own pointer device, which drag commands move (\"\" = none)")

    def __post_init__(self) -> None:
        if self.listen:
            try:
                parse_listen(self.listen)
            except ValueError as exc:
                raise ValueError(f"listen: {exc}") from None
        for origin in self.allowed_origins:
            _check_origin(origin)
        if self.device and any(c in self.device for c in ":?/="):
            raise ValueError(f"device: expected a device name without : ? / =, got {self.device!r}")

    @property
    def address(self) -> tuple[str, int] | None:
        """(host, port) to listen on, or None when the endpoint is off."""
        return parse_listen(self.listen) if self.listen else None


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
class OutputConfig:
    """One ``[[output]]`` (or ``run --output URL``): a publisher of the stream (``arcball_hid.outputs``)."""

    url: str
    name: str = ""


@dataclass(frozen=True, slots=True)
class Config:
    """The whole configuration file."""

    daemon: DaemonConfig = field(default_factory=DaemonConfig)
    devices: tuple[DeviceConfig, ...] = ()
    spnav: SpnavConfig = field(default_factory=SpnavConfig)
    web: WebConfig = field(default_factory=WebConfig)
    path: str = field(default="", compare=False)
    outputs: tuple[OutputConfig, ...] = ()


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

TOP_KEYS = ("daemon", "device", "output", "spnav", "web")
DEVICE_KEYS = ("name", "url", "profile")
OUTPUT_KEYS = ("url", "name")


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


def check_output_url(url: str, name: str, path: str, key: str) -> OutputConfig:
    """A malformed output URL is a config error (exit 2): build the output (which parses
    the URL, reads the files it names and connects to nothing) and discard it."""
    try:
        open_output(url, name=name)
    except OutputError as exc:
        raise ConfigError(f"{exc} (output URLs: {', '.join(f'{s}://...' for s in OUTPUT_SCHEMES)}; "
                          "see docs/outputs.md)", path=path, key=key) from None
    return OutputConfig(url=url, name=name)


def outputs_from_tables(tables: Any, path: str) -> tuple[OutputConfig, ...]:
    """The ``[[output]]`` tables: ``url`` (required) and ``name`` (optional, unique)."""
    if not isinstance(tables, list):
        raise ConfigError("expected [[output]] tables", path=path, key="output")
    outputs: list[OutputConfig] = []
    for i, table in enumerate(tables):
        where = f"output[{i}]"
        if not isinstance(table, dict):
            raise ConfigError("expected a table", path=path, key=where)
        unknown = sorted(set(table) - set(OUTPUT_KEYS))
        if unknown:
            raise ConfigError(f"unknown key (allowed: {', '.join(OUTPUT_KEYS)})", path=path,
                              key=f"{where}.{unknown[0]}")
        for key in OUTPUT_KEYS:
            if key in table and (not isinstance(table[key], str) or not table[key]):
                raise ConfigError(f"got {table[key]!r}, expected a non-empty string", path=path, key=f"{where}.{key}")
        if "url" not in table:
            raise ConfigError("missing key (expected an output URL such as \"mqtt://broker/arcball\", "
                              "\"osc://127.0.0.1:9000\" or \"opentrack://127.0.0.1:4242\")",
                              path=path, key=f"{where}.url")
        name = table.get("name", "")
        if name and any(o.name == name for o in outputs):
            raise ConfigError(f"duplicate output name {name!r} (names must be unique)", path=path,
                              key=f"{where}.name")
        outputs.append(check_output_url(table["url"], name, path, f"{where}.url"))
    return tuple(outputs)


def config_from_dict(data: Mapping[str, Any], path: str = "<config>") -> Config:
    """Check an already-parsed TOML document (``load_config`` without the file)."""
    unknown = sorted(set(data) - set(TOP_KEYS))
    if unknown:
        raise ConfigError(f"unknown key (allowed: {', '.join(TOP_KEYS)})", path=path, key=unknown[0])
    daemon = _build(DaemonConfig, data.get("daemon", {}), path, "daemon")
    web = _build(WebConfig, data.get("web", {}), path, "web")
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
    outputs = outputs_from_tables(data.get("output", []), path)
    spnav = _build(SpnavConfig, data.get("spnav", {}), path, "spnav")
    if spnav.device and spnav.device not in names:
        raise ConfigError(f"got {spnav.device!r}, expected the name of a configured device "
                          f"({', '.join(sorted(names)) or 'none configured'}) or \"\"", path=path,
                          key="spnav.device")
    return Config(daemon=daemon, devices=tuple(devices), path=path, outputs=outputs, spnav=spnav, web=web)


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
