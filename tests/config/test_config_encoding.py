"""A config file that is not UTF-8 is a ConfigError naming the file, like any other bad file.

Found by bench/fuzz.py (target ``config``): tomllib raises UnicodeDecodeError,
not TOMLDecodeError, for such a file, and it escaped ``load_config`` (so
``arcball-hid run`` died with a traceback, and a SIGHUP reload task with it).
"""

from __future__ import annotations

import pytest

from arcball_hid.config import load_config
from arcball_hid.errors import ConfigError


@pytest.mark.parametrize("content", [b'[[device]]\nurl = "sim"\nname = "\xfe"\n', b"\xba", b'# caf\xe9\n'])
def test_a_config_file_that_is_not_utf8_is_a_config_error(tmp_path, content):
    path = tmp_path / "bad.toml"
    path.write_bytes(content)
    with pytest.raises(ConfigError, match="UTF-8") as info:
        load_config(path)
    assert info.value.path == str(path)
