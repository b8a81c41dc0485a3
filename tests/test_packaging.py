"""The wheel ships every file of configs/ (pyproject's data-files), so an
installed arcball-hid finds its default config, profiles, units and udev rule
under <prefix>/share/arcball-hid exactly as a source tree finds them."""

import fnmatch
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_every_shipped_config_file_is_in_the_wheel_data_files():
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    data_files = pyproject["tool"]["setuptools"]["data-files"]
    patterns = [p for globs in data_files.values() for p in globs]
    shipped = sorted(
        str(p.relative_to(ROOT)) for p in (ROOT / "configs").rglob("*") if p.is_file()
    )
    assert shipped, "configs/ is empty"
    missing = [f for f in shipped if not any(fnmatch.fnmatch(f, pat) and f.count("/") == pat.count("/") for pat in patterns)]
    assert missing == []


def test_profiles_install_beside_the_default_config():
    data_files = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["data-files"]
    assert "configs/profiles/*.toml" in data_files["share/arcball-hid/profiles"]
    assert "configs/default.toml" in data_files["share/arcball-hid"] or "configs/*.toml" in data_files["share/arcball-hid"]
