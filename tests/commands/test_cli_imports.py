"""A command loads what it uses: `arcball-hid ctl`/`subscribe` start without numpy or the HID
stack (their users call them from scripts, often once a second), and the full help still
lists every command."""

from __future__ import annotations

import subprocess
import sys

import pytest

from arcball_hid import cli


@pytest.mark.parametrize("argv", [["ctl", "--socket", "/nonexistent/arcball.sock", "get"], ["subscribe", "--help"]])
def test_a_light_command_does_not_import_numpy(argv):
    code = ("import sys\nfrom arcball_hid.cli import main\n"
            "try:\n    main(sys.argv[1:])\nexcept SystemExit:\n    pass\n"
            "print('numpy' in sys.modules, 'arcball_hid.hidspec.decode' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True, timeout=60)
    assert out.stdout.strip().splitlines()[-1] == "False False", out.stdout + out.stderr


def test_the_full_help_lists_every_command(capsys):
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    text = capsys.readouterr().out
    for name in cli.COMMAND_MODULES:
        assert name in text


def test_a_misspelt_command_is_refused_with_the_list_of_commands(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["ctll"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "invalid choice: 'ctll'" in err and "replay" in err
