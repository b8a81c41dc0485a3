"""Config loading: TOML -> frozen dataclasses, every bad key or value rejected by name."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import pytest

from arcball_hid import config
from arcball_hid.config import quirks
from arcball_hid.config import (
    Config,
    DaemonConfig,
    PointerSettings,
    load_config,
    load_profile,
    settings_docs,
)
from arcball_hid.errors import ConfigError
from arcball_hid.reports import DeviceInfo

ROOT = Path(__file__).resolve().parents[2]


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "config.toml"
    path.write_text(text)
    return path


def test_builtin_default_is_the_dataclass_defaults():
    cfg = load_config(None)
    assert cfg.daemon == DaemonConfig()
    assert cfg.devices == ()
    assert cfg.daemon.socket_mode == 0o600


def test_default_toml_spells_out_every_daemon_key():
    text = (ROOT / "configs" / "default.toml").read_text()
    for f in dataclasses.fields(DaemonConfig):
        assert re.search(rf"^{f.name} = ", text, re.M), f.name


def test_full_daemon_table(tmp_path):
    path = write(tmp_path, """
[daemon]
socket = "/tmp/x.sock"
socket_mode = 0o660
socket_group = "input"
tcp = "127.0.0.1:7878"
state_file = "/tmp/state.json"
state_interval_ms = 50
max_line_bytes = 1024
log_level = "debug"
""")
    d = load_config(path).daemon
    assert (d.socket, d.socket_mode, d.socket_group, d.tcp) == ("/tmp/x.sock", 0o660, "input", "127.0.0.1:7878")
    assert (d.state_file, d.state_interval_ms, d.max_line_bytes, d.log_level) == ("/tmp/state.json", 50, 1024,
                                                                               "debug")
    with pytest.raises(dataclasses.FrozenInstanceError):
        d.socket = "y"


@pytest.mark.parametrize("text, key, expected", [
    ("[daemon]\nsokcet = 'x'\n", "daemon.sokcet", "allowed: socket, socket_mode"),
    ("[daemon]\nlog_level = 'loud'\n", "daemon.log_level", "one of 'debug', 'info', 'warning', 'error'"),
    ("[daemon]\nstate_interval_ms = 'fast'\n", "daemon.state_interval_ms", "expected an integer"),
    ("[daemon]\nstate_interval_ms = 0\n", "daemon.state_interval_ms", ">= 1"),
    ("[daemon]\ntcp_allow_remote = 1\n", "daemon.tcp_allow_remote", "true or false"),
    ("[daemon]\ntcp = '0.0.0.0:80'\n", "daemon.tcp", "tcp_allow_remote"),
    ("[daemon]\ntcp = 'nohost'\n", "daemon.tcp", "host:port"),
    ("[deamon]\n", "deamon", "allowed: daemon, device"),
    ("[[device]]\nname = 'a'\n", "device[0].url", "device URL"),
    ("[[device]]\nurl = 'sim'\nbogus = 1\n", "device[0].bogus", "allowed: name, url, profile"),
    ("[[device]]\nurl = 'sim'\n[device.filter]\nbeta = 'x'\n", "device[0].filter.beta", "a number"),
    ("[[device]]\nurl = 'sim'\n[device.filter]\nmin_cutoff_hz = 0\n", "device[0].filter.min_cutoff_hz", "> 0"),
    ("[[device]]\nurl = 'sim'\n[device.filter]\nbeta2 = 1\n", "device[0].filter.beta2", "allowed: enabled"),
    ("[[device]]\nurl = 'sim'\n[device.drag]\nmode = 'auto'\n", "device[0].drag.mode", "'button', 'clutch'"),
    ("[[device]]\nurl = 'sim'\n[device.drag]\nbuttons = [1, 'x']\n", "device[0].drag.buttons[1]", "integer"),
    ("[[device]]\nurl = 'sim'\n[device.constraint]\naxes = 'screen'\n", "device[0].constraint.axes",
     "'view', 'body', 'world', 'config'"),
    ("[[device]]\nurl = 'sim'\n[device.constraint]\nconfig_axes = [[1, 0]]\n",
     "device[0].constraint.config_axes[0]", "array of 3 numbers"),
    ("[[device]]\nurl = 'sim'\n[device.constraint]\nconfig_axes = [[0, 0, 0]]\n",
     "device[0].constraint.config_axes[0]", "non-zero"),
    ("[[device]]\nurl = 'sim'\n[[device.encoder]]\nframe = 'world'\n", "device[0].encoder[0].frame",
     "'view', 'body'"),
    ("[[device]]\nurl = 'sim'\nprofile = 'joystick'\n", "device[0].profile", "allowed: auto,"),
    ("[[device]]\nurl = 'sim'\nname = 'a'\n[[device]]\nurl = 'sim'\nname = 'a'\n", "device[1].name",
     "duplicate"),
    ("[[device]]\nurl = 'sim'\ncpi = 1.5\n", "device[0].cpi", "integer"),
    ("[[device]]\nurl = 'sim'\nrotation_deg = 400\n", "device[0].rotation_deg", "<= 360"),
])
def test_bad_config_names_file_key_and_allowed_values(tmp_path, text, key, expected):
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    err = info.value
    assert err.path == str(path)
    assert err.key == key
    assert expected in str(err)
    assert str(path) in str(err) and key in str(err)


def test_not_toml_and_missing_file(tmp_path):
    path = write(tmp_path, "[daemon\n")
    with pytest.raises(ConfigError, match="not valid TOML") as info:
        load_config(path)
    assert info.value.path == str(path)
    with pytest.raises(ConfigError, match="file not found"):
        load_config(tmp_path / "nope.toml")


def test_device_layers_defaults_profile_then_device(tmp_path):
    path = write(tmp_path, """
[[device]]
name = "ball"
url = "sim"
profile = "trackball"
counts_per_radius = 2000
rotation_deg = 90
[device.filter]
beta = 20.5
[device.drag]
rest_ms = 100
""")
    cfg = load_config(path)
    (dev,) = cfg.devices
    assert (dev.name, dev.url, dev.profile) == ("ball", "sim", "trackball")
    p = dev.pointer
    assert p.counts_per_radius == 2000.0 and p.radius_counts() == 2000.0
    assert p.rotation_deg == 90.0
    assert p.filter.beta == 20.5
    assert p.filter.dead_band == load_profile("trackball").filter.dead_band  # from the profile
    assert p.drag.mode == "clutch" and p.drag.rest_ms == 100.0 and p.drag.return_to_center
    assert dev.settings_for(DeviceInfo("whatever", b"")) == p  # an explicit profile never re-matches


def test_counts_per_radius_from_cpi_and_size():
    p = PointerSettings(cpi=800, radius_mm=25.4)
    assert p.radius_counts() == 800.0
    assert PointerSettings().radius_counts() == pytest.approx(2000.0)


def test_axes_and_quaternions_are_normalized(tmp_path):
    path = write(tmp_path, """
[[device]]
url = "sim"
[device.constraint]
config_axes = [[2, 0, 0], [1, 1, 0]]
world_orientation = [2, 0, 0, 0]
[[device.encoder]]
axis = [0, 0, 5]
""")
    p = load_config(path).devices[0].pointer
    assert p.constraint.config_axes[0] == (1.0, 0.0, 0.0)
    assert p.constraint.config_axes[1] == pytest.approx((0.5 ** 0.5, 0.5 ** 0.5, 0.0))
    assert p.constraint.world_orientation == (1.0, 0.0, 0.0, 0.0)
    assert len(p.encoder) == 1 and p.encoder[0].axis == (0.0, 0.0, 1.0)


@pytest.mark.parametrize("name", ["mouse", "trackball", "encoders", "tablet"])
def test_every_builtin_profile_loads(name):
    settings = load_profile(name)
    assert isinstance(settings, PointerSettings)


def test_profile_expectations():
    assert load_profile("mouse").drag.mode == "button"
    assert load_profile("trackball").drag.mode == "clutch"
    assert load_profile("trackball").drag.return_to_center
    assert not load_profile("encoders").filter.enabled
    assert not load_profile("tablet").wrap


@pytest.mark.parametrize("info, profile", [
    (DeviceInfo("Kensington Slimblade Trackball", b"", vendor_id=0x047D, product_id=0x2041), "trackball"),
    (DeviceInfo("some name", b"", vendor_id=0x056E, product_id=0x010C), "trackball"),  # by id alone
    (DeviceInfo("arcball-hid sim trackball", b""), "trackball"),
    (DeviceInfo("QEMU QEMU USB Tablet", b"", vendor_id=0x0627, product_id=0x0001), "tablet"),
    (DeviceInfo("QEMU QEMU USB Mouse", b"", vendor_id=0x0627, product_id=0x0001), "mouse"),
    (DeviceInfo("arcball-hid sim encoder box", b""), "encoders"),
    (DeviceInfo("Logitech Expert Mouse", b""), "trackball"),  # trackball priority beats "*mouse*"
    (DeviceInfo("thing", b""), None),
])
def test_quirks_match_by_id_and_name(info, profile):
    assert quirks.match_profile(info, config.read_matches(config.profile_dirs())) == profile


def test_auto_profile_resolves_at_connect(tmp_path):
    path = write(tmp_path, "[[device]]\nurl = 'sim'\n[device.drag]\nrest_ms = 80\n")
    (dev,) = load_config(path).devices
    assert dev.profile == "auto" and dev.pointer.drag.mode == "button"  # no device yet: plain defaults
    ball = dev.settings_for(DeviceInfo("arcball-hid sim trackball", b""))
    assert ball.drag.mode == "clutch" and ball.drag.rest_ms == 80.0  # the device's own key wins


def test_user_profile_dir_wins_and_bad_match_rejected(tmp_path):
    mine = tmp_path / "profiles"
    mine.mkdir()
    (mine / "trackball.toml").write_text("[match]\nname = ['*']\n[pointer]\ncpi = 400\n")
    path = write(tmp_path, f"[daemon]\nprofile_dirs = ['{mine}']\n[[device]]\nurl = 'sim'\n"
                           "profile = 'trackball'\n")
    assert load_config(path).devices[0].pointer.cpi == 400
    (mine / "trackball.toml").write_text("[match]\nusb = ['47d:2041']\n")
    with pytest.raises(ConfigError, match="vvvv:pppp") as info:
        quirks.match_profile(DeviceInfo("x", b""), config.read_matches(config.profile_dirs((str(mine),))))
    assert info.value.key == "match.usb[0]"
    (mine / "trackball.toml").write_text("[pointer]\nwarp = true\n")
    with pytest.raises(ConfigError, match="unknown key") as info:
        load_config(path)
    assert info.value.key == "pointer.warp" and info.value.path == str(mine / "trackball.toml")


def test_usb_id_round_trip():
    for vid, pid in [(0, 0), (0x047D, 0x2041), (0xFFFF, 0xABCD)]:
        assert quirks.parse_usb_id(quirks.format_usb_id(vid, pid)) == (vid, pid)
    match = quirks.ProfileMatch("x", usb=((1, 2),), name=("*a*",), priority=3)
    assert quirks.ProfileMatch.from_table("x", match.to_table(), "p") == match


def test_docs_config_md_documents_every_key():
    text = (ROOT / "docs" / "config.md").read_text()
    keys = [f"daemon.{f.name}" for f in dataclasses.fields(DaemonConfig)]
    keys += [row[0] for row in settings_docs()]
    missing = [k for k in keys if f"`{k}`" not in text]
    assert not missing, missing


def test_config_is_frozen_and_comparable():
    assert Config() == Config()
    with pytest.raises(dataclasses.FrozenInstanceError):
        PointerSettings().cpi = 3


def test_docs_example_is_a_valid_config():
    import tomllib

    text = (ROOT / "docs" / "config.md").read_text()
    example = text.split("```toml")[1].split("```")[0]
    cfg = config.config_from_dict(tomllib.loads(example), "docs/config.md")
    assert [d.name for d in cfg.devices] == ["ball", "knobs"]
    assert cfg.devices[0].pointer.rotation_deg == 90.0


@pytest.mark.parametrize("url", ["nosuch:x", "hid:zz:yy", "sim?bogus=1", "serial:/dev/ttyACM0?baud=abc"])
def test_a_malformed_device_url_is_a_config_error_naming_the_key(tmp_path, url):
    path = tmp_path / "c.toml"
    path.write_text(f'[[device]]\nname = "ball"\nurl = "{url}"\n')
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert err.value.path == str(path) and err.value.key == "device[0].url"
    assert url.split(":")[0].split("?")[0] in str(err.value)


def test_run_with_a_malformed_device_url_exits_2(tmp_path, capsys):
    from arcball_hid.cli import main

    rc = main(["run", "--device", "hid:zz:yy", "--duration", "1",
               "--socket", str(tmp_path / "s"), "--state", str(tmp_path / "st.json")])
    assert rc == 2
    assert "device[0].url" in capsys.readouterr().err


@pytest.mark.parametrize("key, value", [("radius_mm", 1e308), ("cpi", 10**9), ("counts_per_radius", 1e300)])
def test_sizes_whose_counts_per_radius_would_overflow_are_refused(tmp_path, key, value):
    path = tmp_path / "c.toml"
    path.write_text(f'[[device]]\nname = "ball"\nurl = "sim"\nprofile = "trackball"\n{key} = {value!r}\n')
    with pytest.raises(ConfigError, match="expected a value <="):
        load_config(path)


def test_spnav_table_is_checked_and_documented(tmp_path):
    from arcball_hid.config import SpnavConfig

    text = (ROOT / "docs" / "config.md").read_text()
    missing = [f.name for f in dataclasses.fields(SpnavConfig) if f"`spnav.{f.name}`" not in text]
    assert not missing, missing
    cfg = config.config_from_dict({"spnav": {"enabled": True, "wheel": "-z", "dials": ["x", "y"]},
                                   "device": [{"name": "ball", "url": "sim"}]})
    assert cfg.spnav.enabled and cfg.spnav.wheel == "-z" and cfg.spnav.dials == ("x", "y")
    with pytest.raises(ConfigError, match=r"spnav\.wheel: got 'up', expected one of"):
        config.config_from_dict({"spnav": {"wheel": "up"}})
    with pytest.raises(ConfigError, match=r"spnav\.device: got 'nope', expected the name of a configured device"):
        config.config_from_dict({"spnav": {"device": "nope"}, "device": [{"name": "ball", "url": "sim"}]})
    with pytest.raises(ConfigError, match=r"spnav\.full_scale_dps: got 0\.0, expected a value > 0"):
        config.config_from_dict({"spnav": {"full_scale_dps": 0}})


def test_the_web_section_is_documented_and_spelled_out_with_its_defaults():
    from arcball_hid.config import WebConfig

    docs = (ROOT / "docs" / "config.md").read_text()
    default = (ROOT / "configs" / "default.toml").read_text()
    for f in dataclasses.fields(WebConfig):
        assert f"`web.{f.name}`" in docs, f.name
        assert f"\n{f.name} = " in default, f.name
    assert config.load_config(None).web == WebConfig()


@pytest.mark.parametrize("table, key, expected", [
    ({"listen": "localhost:http"}, "web.listen", "[HOST:]PORT"),
    ({"listen": 8765}, "web.listen", "a string"),
    ({"allowed_origins": ["https://app.example/path"]}, "web.allowed_origins", "no path"),
    ({"allowed_origins": ["*"]}, "web.allowed_origins", "no wildcard"),
    ({"allow_control": "yes"}, "web.allow_control", "true or false"),
    ({"device": "a:b"}, "web.device", "device name"),
    ({"port": 1}, "web.port", "allowed: listen"),
])
def test_bad_web_keys_name_the_file_the_key_and_what_was_expected(table, key, expected):
    with pytest.raises(ConfigError) as exc:
        config.config_from_dict({"web": table}, "my.toml")
    assert "my.toml" in str(exc.value) and key in str(exc.value) and expected in str(exc.value)
