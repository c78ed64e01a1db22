"""The layering rule of DESIGN.md: the pure packages never import I/O, async or visualisation.

Checked two ways for each pure package that exists (``sarplanner.core`` must exist):

* at run time, in a fresh interpreter (so that modules imported by other tests or by pytest
  plugins cannot hide or fake a violation): after importing the package none of asyncio,
  pymavlink, mavsdk, rerun is in ``sys.modules``, and ``socket``, if loaded at all, was not
  imported by a sarplanner module. ``socket`` gets this weaker form because scipy itself loads
  it (scipy -> numpy.testing -> importlib.metadata -> email.utils -> socket), and scipy is an
  allowed dependency of the core;
* statically: no module of the package has an ``import`` of any of them, even one inside a
  function that the run-time check would not execute.
"""

from __future__ import annotations

import ast
import importlib.util
import json
import subprocess
import sys
from pathlib import Path

PURE_PACKAGES = ["sarplanner.core", "sarplanner.planning", "sarplanner.network", "sarplanner.sim"]
REQUIRED = {"sarplanner.core"}  # the others are checked once they exist
FORBIDDEN = ["asyncio", "pymavlink", "mavsdk", "rerun", "socket"]
LOADED_BY_ALLOWED_DEPENDENCIES = {"socket"}  # see the module docstring

_PROBE = r"""
import importlib, importlib.util, json, sys

packages, forbidden = json.loads(sys.argv[1]), json.loads(sys.argv[2])


def _is_forbidden(name):
    return any(name == f or name.startswith(f + ".") for f in forbidden)


class _Recorder:
    # Notes which module first imported each forbidden module; never finds anything itself.
    importers = {}

    def find_spec(self, name, path=None, target=None):
        if _is_forbidden(name) and name not in self.importers:
            frame = sys._getframe(1)
            while frame is not None and (frame.f_code.co_filename.startswith("<frozen")
                                         or "importlib" in frame.f_code.co_filename):
                frame = frame.f_back
            self.importers[name] = frame.f_globals.get("__name__", "?") if frame else "?"
        return None


sys.meta_path.insert(0, _Recorder())
report = {}
for name in packages:
    try:
        found = importlib.util.find_spec(name) is not None
    except ModuleNotFoundError:  # a parent package is missing
        found = False
    if not found:
        report[name] = None
        continue
    importlib.import_module(name)
    report[name] = {m: _Recorder.importers.get(m, "?") for m in sorted(sys.modules) if _is_forbidden(m)}
print(json.dumps(report))
"""


def _probe(packages: list[str]) -> dict[str, dict[str, str] | None]:
    """Import ``packages`` one after the other in a fresh interpreter; for each, the forbidden
    modules loaded so far and the module that first imported each (``None``: no such package)."""
    out = subprocess.run(
        [sys.executable, "-c", _PROBE, json.dumps(packages), json.dumps(FORBIDDEN)],
        capture_output=True, text=True, timeout=120, check=False)
    assert out.returncode == 0, f"importing {packages} failed:\n{out.stderr}"
    return json.loads(out.stdout.strip().splitlines()[-1])


def _violations(loaded: dict[str, str]) -> dict[str, str]:
    bad = {}
    for module, importer in loaded.items():
        top = module.split(".")[0]
        if top in LOADED_BY_ALLOWED_DEPENDENCIES and not importer.startswith("sarplanner"):
            continue
        bad[module] = importer
    return bad


def _static_imports(package: str) -> list[str]:
    """``file:line module`` for every import of a forbidden module in the package's sources."""
    spec = importlib.util.find_spec(package)
    assert spec is not None and spec.submodule_search_locations
    found = []
    for root in spec.submodule_search_locations:
        for path in sorted(Path(root).rglob("*.py")):
            tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
            for node in ast.walk(tree):
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names = [node.module]
                else:
                    continue
                for n in names:
                    if n.split(".")[0] in FORBIDDEN:
                        found.append(f"{path.name}:{node.lineno} {n}")
    return found


def _exists(package: str) -> bool:
    try:
        return importlib.util.find_spec(package) is not None
    except ModuleNotFoundError:
        return False


def test_probe_detects_forbidden_imports_and_their_importer():
    # the probe must be able to see a violation, or the real checks below prove nothing
    report = _probe(["json", "http.client", "asyncio"])
    assert report["json"] == {}
    assert "socket" in report["http.client"]
    assert report["asyncio"]["asyncio"] == "__main__"
    assert _violations({"socket": "sarplanner.core.x"}) == {"socket": "sarplanner.core.x"}
    assert _violations({"socket": "email.utils", "asyncio": "scipy"}) == {"asyncio": "scipy"}
    assert _probe(["sarplanner.no_such_package"])["sarplanner.no_such_package"] is None


def test_pure_packages_import_no_io_async_or_visualisation():
    checked = []
    for name in PURE_PACKAGES:
        report = _probe([name])  # each package alone, in its own interpreter
        loaded = report[name]
        if loaded is None:
            assert name not in REQUIRED, f"{name} is missing"
            continue
        checked.append(name)
        assert _violations(loaded) == {}, f"importing {name} pulled in (module: first importer) {loaded}"
        assert _static_imports(name) == [], f"{name} imports a forbidden module"
    assert "sarplanner.core" in checked
    # and all of them in one interpreter
    together = _probe(checked)
    assert _violations(together[checked[-1]]) == {}


def test_static_scan_sees_imports_inside_functions(tmp_path, monkeypatch):
    pkg = tmp_path / "layering_probe_pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "m.py").write_text("def f():\n    import asyncio\n    from pymavlink import mavutil\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert _exists("layering_probe_pkg")
    assert _static_imports("layering_probe_pkg") == ["m.py:2 asyncio", "m.py:3 pymavlink"]
