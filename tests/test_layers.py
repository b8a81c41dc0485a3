"""The layout's rules, checked on the import graph: no upward import, the pure
stages never import the config loader or the service, quirks does not read files,
and a subscribing program does not pay for numpy."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import arcball_hid

PKG = Path(arcball_hid.__file__).parent


def imports_of(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
    return {n for n in names if n.startswith("arcball_hid")}


def package_imports(sub: str) -> dict[str, set[str]]:
    return {str(p.relative_to(PKG)): imports_of(p) for p in sorted((PKG / sub).rglob("*.py"))}


def test_the_pure_stages_import_nothing_above_them():
    above = ("arcball_hid.config", "arcball_hid.service", "arcball_hid.outputs", "arcball_hid.sources",
             "arcball_hid.commands", "arcball_hid.client", "arcball_hid.cli")
    for sub in ("pointer", "hidspec"):
        for path, names in package_imports(sub).items():
            bad = sorted(n for n in names if n.startswith(above))
            assert bad == [], f"{path} imports {bad}"
    for name in ("arcball.py", "quaternion.py", "framing.py", "wire.py", "reports.py", "spnav_protocol.py",
                 "spnav_motion.py"):
        bad = sorted(n for n in imports_of(PKG / name) if n.startswith(above))
        assert bad == [], f"{name} imports {bad}"


def test_quirks_is_pure_and_sources_and_outputs_do_not_import_the_service():
    assert not any(n.startswith("arcball_hid.config.loader") for n in imports_of(PKG / "config" / "quirks.py"))
    for sub in ("sources", "outputs"):
        for path, names in package_imports(sub).items():
            bad = sorted(n for n in names if n.startswith(("arcball_hid.service", "arcball_hid.commands")))
            assert bad == [], f"{path} imports {bad}"


def test_backends_import_no_sibling_backend():
    backends = {p.stem for p in (PKG / "sources").glob("*.py")} - {"__init__", "base", "_node"}
    for path, names in package_imports("sources").items():
        stem = Path(path).stem
        siblings = sorted(n for n in names if n.rsplit(".", 1)[-1] in backends - {stem}
                          and n.startswith("arcball_hid.sources."))
        # sim runs the serial protocol in-process: the one allowed use of a sibling.
        if stem == "sim":
            siblings = [n for n in siblings if n != "arcball_hid.sources.serial"]
        assert siblings == [], f"{path} imports {siblings}"


def test_every_public_entry_point_imports_and_the_client_needs_no_numpy():
    code = ("import sys; import arcball_hid.client, arcball_hid.wire, arcball_hid.quaternion; "
            "assert 'numpy' not in sys.modules, 'numpy'; "
            "from arcball_hid.config import load_config; import arcball_hid.arcball; "
            "import arcball_hid.service.daemon")
    subprocess.run([sys.executable, "-c", code], check=True)
