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


def test_no_pass_only_exception_handlers_anywhere():
    """A handler whose whole body is ``pass`` hides why the error is fine to drop:
    ``contextlib.suppress`` with the reason beside it, or real handling, instead.
    Over every Python file of the package, the firmware, the benches and the tests."""
    import ast

    files = [p for d in ("arcball_hid", "firmware_sim", "bench", "tests", "clients")
             for p in sorted((ROOT / d).rglob("*.py"))]
    offenders = []
    for path in files:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ExceptHandler) and all(isinstance(s, ast.Pass) for s in node.body):
                offenders.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert len(files) > 100 and offenders == []


def test_the_viewer_page_ships_as_package_data():
    from arcball_hid.outputs.web import PAGE_FILES

    package_data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    patterns = package_data["arcball_hid.outputs"]
    page = ROOT / "arcball_hid" / "outputs" / "web_page"
    names = {name for name, _ in PAGE_FILES.values()}
    assert {p.name for p in page.iterdir()} == names  # every file served, nothing else shipped
    assert all(any(fnmatch.fnmatch(f"web_page/{n}", pat) for pat in patterns) for n in names)
    # The vendored three.js keeps its licence and names its release.
    assert "MIT" in (page / "three.LICENSE").read_text()
    assert '"170"' in (page / "three.module.min.js").read_text()  # r170, as README and docs/web.md say
