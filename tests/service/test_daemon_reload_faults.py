"""SIGHUP with a broken config, every way a file can be broken: the old config stays in force, the error is
logged (naming the file), the daemon keeps serving, and the next good file is applied.

The real daemon in its own process; the signal is a real SIGHUP.
"""

from __future__ import annotations

import shutil
import signal

import pytest

from helpers.daemon import DaemonProcess, poll, short_dir

GOOD = '[[device]]\nname = "one"\nurl = "serial:{absent}"\n'
BROKEN = {
    "not TOML": b"[[device]\nname = ",
    "not UTF-8": b'[[device]]\nname = "\xfe\xff"\nurl = "sim"\n',
    "unknown key": b'[[device]]\nname = "x"\nurl = "sim"\nwheel_speed = 3\n',
    "bad URL": b'[[device]]\nname = "x"\nurl = "serial:/dev/x?speed=9"\n',
    "missing profile": b'[[device]]\nname = "x"\nurl = "sim"\nprofile = "nope"\n',
    "bad daemon value": b"[daemon]\nstate_interval_ms = 'fast'\n",
    "deleted": None,
}


@pytest.fixture
def workdir():
    d = short_dir()
    yield d
    shutil.rmtree(d, ignore_errors=True)


def test_sighup_with_a_broken_config_keeps_the_old_one(workdir):
    config = workdir / "config.toml"
    config.write_text(GOOD.format(absent=workdir / "absent"))
    d = DaemonProcess(workdir, "--config", str(config)).start()
    try:
        with d.client() as c:
            c.set((0.0, 1.0, 0.0, 0.0), device="one")
        for n, (what, content) in enumerate(BROKEN.items(), start=1):
            if content is None:
                config.unlink()
            else:
                config.write_bytes(content)
            d.signal(signal.SIGHUP)
            poll(lambda n=n: d.log_text().count("reload failed") == n, what=f"the reload error ({what})")
            line = [ln for ln in d.log_text().splitlines() if "reload failed" in ln][-1]
            assert str(config) in line, (what, line)
            status = d.status()
            assert [x["name"] for x in status["devices"]] == ["one"], what
            assert status["config"] == str(config)
            with d.client() as c:
                assert c.get("one").q == (0.0, 1.0, 0.0, 0.0), what  # the device kept its orientation
        assert "Traceback" not in d.log_text()
        config.write_text(GOOD.format(absent=workdir / "absent") + 'profile = "mouse"\n')
        d.signal(signal.SIGHUP)
        poll(lambda: "reloaded devices=one" in d.log_text(), what="the good config applied")
        assert d.stop() == 0
    finally:
        d.stop()
