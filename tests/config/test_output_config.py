"""``[[output]]`` tables and ``run --output``: checked at load time by building the output;
a bad one exits 2 naming the file, the key and the expected grammar."""

from __future__ import annotations

import subprocess
import sys

import pytest

from arcball_hid.config import OutputConfig, config_from_dict, load_config
from arcball_hid.errors import ConfigError
from helpers.daemon import ROOT, DaemonProcess, poll, short_dir


def test_output_tables_are_read():
    cfg = config_from_dict({"output": [{"url": "osc://127.0.0.1:9000/td", "name": "td"},
                                       {"url": "opentrack://127.0.0.1"}]}, path="f.toml")
    assert cfg.outputs == (OutputConfig("osc://127.0.0.1:9000/td", "td"), OutputConfig("opentrack://127.0.0.1", ""))


@pytest.mark.parametrize("tables, key, expected", [
    ([{"url": "osc://127.0.0.1"}], "output[0].url", "needs a host and a port"),
    ([{"url": "osc://h:1"}, {"url": "mqtt://b/x?qos=2"}], "output[1].url", "unknown option 'qos'"),
    ([{"url": "nope://x"}], "output[0].url", "unknown output scheme 'nope'"),
    ([{"url": "mqtt://b/x?protocol=4"}], "output[0].url", "expected one of 3.1.1, 5"),
    ([{"name": "x"}], "output[0].url", "missing key"),
    ([{"url": "osc://h:1", "port": 3}], "output[0].port", "unknown key"),
    ([{"url": 3}], "output[0].url", "expected a non-empty string"),
    ([{"url": "osc://h:1", "name": "a"}, {"url": "osc://h:2", "name": "a"}], "output[1].name", "duplicate"),
    ({"url": "osc://h:1"}, "output", "expected [[output]] tables"),
])
def test_bad_output_tables_name_the_key(tables, key, expected):
    with pytest.raises(ConfigError) as info:
        config_from_dict({"output": tables}, path="lab.toml")
    assert info.value.path == "lab.toml" and info.value.key == key
    assert expected in str(info.value)


def test_a_bad_output_exits_2_naming_file_key_and_grammar(tmp_path):
    cfg = tmp_path / "lab.toml"
    cfg.write_text('[[output]]\nurl = "osc://127.0.0.1:9000"\n[[output]]\nurl = "mqtt://broker:99999/lab"\n')
    out = subprocess.run([sys.executable, "-m", "arcball_hid", "run", "--config", str(cfg), "--duration", "1"],
                         capture_output=True, text=True, timeout=60, cwd=str(ROOT))
    assert out.returncode == 2
    assert str(cfg) in out.stderr and "output[1].url" in out.stderr and "bad port" in out.stderr
    assert "mqtt://[USER[:PASSWORD]@]BROKER[:PORT]" in out.stderr  # the grammar
    out = subprocess.run([sys.executable, "-m", "arcball_hid", "run", "--output", "osc://h:1?x=1", "--duration", "1"],
                         capture_output=True, text=True, timeout=60, cwd=str(ROOT))
    assert out.returncode == 2 and "--output" in out.stderr and "unknown option 'x'" in out.stderr


def test_config_outputs_and_run_output_both_run_and_show_in_status(tmp_path):
    w = short_dir()
    cfg = w / "c.toml"
    cfg.write_text('[[device]]\nname = "s"\nurl = "sim?gesture=circle&rate=125"\n'
                   '[[output]]\nname = "show"\nurl = "osc://127.0.0.1:9/x?rate=5"\n')
    d = DaemonProcess(w, "--config", str(cfg), "--output", "opentrack://127.0.0.1:9?rate=5").start()
    try:
        outs = poll(lambda: (lambda o: o if all(x["counters"]["errors"] for x in o) else None)(d.status()["outputs"]),
                    what="both outputs trying")
        assert [o["name"] for o in outs] == ["show", "opentrack://127.0.0.1:9?rate=5"]
        assert all({"sent", "conflated", "errors"} <= set(o["counters"]) and "connected" in o for o in outs)
    finally:
        assert d.stop() == 0
    assert load_config(cfg).outputs[0].name == "show"
