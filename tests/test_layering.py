"""The layering rules of docs/design.md, checked on the code as it is.

1. Imports point down only. ``LAYERS`` below is the order, bottom first; a module of
   ``sarplanner`` may import its own layer and any layer below it, never one above it nor a
   sibling on its own row. Every module must belong to a layer, so a new one has to be placed.
   The fake autopilots in ``sitl/`` are a vehicle, not part of the planner: they import
   ``sarplanner.core`` and ``sarplanner.wire`` only, and only the composition root that starts
   the bundled fleet imports them. Checked statically on every ``import`` (``ast``, so also the
   lazy ones inside functions and under ``TYPE_CHECKING``), and at run time for the adapters
   (importing them loads neither the service nor sitl).
2. The pure packages never import I/O, async or visualisation, checked two ways for each pure
   package that exists (``sarplanner.core`` must exist):

   * at run time, in a fresh interpreter (so that modules imported by other tests or by pytest
     plugins cannot hide or fake a violation): after importing the package none of asyncio,
     pymavlink, mavsdk, rerun is in ``sys.modules``, and ``socket``, if loaded at all, was not
     imported by a sarplanner module. ``socket`` gets this weaker form because scipy itself loads
     it (scipy -> numpy.testing -> importlib.metadata -> email.utils -> socket), and scipy is an
     allowed dependency of the core;
   * statically: no module of the package has an ``import`` of any of them, even one inside a
     function that the run-time check would not execute.
3. The neutral modules that both sides of a boundary share and that promise it (the payload
   report's format, MAVLink signing, the vehicle port) import the standard library and lower
   layers only.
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


def _probe(packages: list[str], forbidden: list[str] = FORBIDDEN) -> dict[str, dict[str, str] | None]:
    """Import ``packages`` one after the other in a fresh interpreter; for each, the forbidden
    modules loaded so far and the module that first imported each (``None``: no such package)."""
    out = subprocess.run(
        [sys.executable, "-c", _PROBE, json.dumps(packages), json.dumps(forbidden)],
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


# --- 1. imports point down only ---------------------------------------------------------------

REPO = Path(__file__).resolve().parents[1]

# Bottom first. A module imports its own layer and the rows below; names on one row are siblings
# and import none of each other. "sarplanner" alone is the package's __init__ (its version).
LAYERS: list[tuple[str, ...]] = [
    ("sarplanner", "sarplanner.errors",              # the exception tree (standard library only)
     "sarplanner.child_processes"),                  # signals in the processes it starts (stdlib)
    ("sarplanner.core",                              # pure math, numpy/scipy
     "sarplanner.wire",                              # wire formats shared with the vehicles (stdlib)
     "sarplanner.vehicle_port"),                     # the Vehicle protocol the service and adapters meet at
    ("sarplanner.planning", "sarplanner.sources", "sarplanner.events"),
    ("sarplanner.network",),                         # the decentralised nodes (use planning)
    ("sarplanner.sim",),                             # offline loop and campaigns
    ("sarplanner.mission",),                         # mission TOML -> Mission (uses sim.scenario, sources)
    ("sarplanner.adapters", "sarplanner.bench"),     # pymavlink, MAVSDK, Rerun, files; benchmarks
    ("sarplanner.service",),                         # the asyncio runtime; launch.py composes a run
    ("sarplanner.cli",),                             # the command line
]
SITL = "sitl"
SITL_MAY_IMPORT = ("sarplanner.core", "sarplanner.wire", "sarplanner.child_processes")
# who starts the bundled fake fleet: `sarplanner sitl`, the launcher of a run and its helper (bundled.py)
SITL_IMPORTED_BY = ("sarplanner.cli", "sarplanner.service.launch", "sarplanner.service.bundled")
# neutral modules shared across a boundary that promise the standard library (and lower layers) only
STDLIB_ONLY = ("sarplanner.wire.payload_format", "sarplanner.wire.signing", "sarplanner.vehicle_port",
               "sarplanner.child_processes")
# The service's runtime sees vehicles and peers through ports; which adapter serves them is chosen
# where a run (launch.py: make_link, the bundled fleet) or a node (node_runtime.fly_node) is put together.
SERVICE_WIRING = ("sarplanner.service.launch", "sarplanner.service.node_runtime")
# the libraries of the edges and who may import them: the adapters; the MAVLink codec also the wire
# layer (a frame parser both sides share) and the fake vehicles
EDGE_LIBRARIES = {
    "pymavlink": ("sarplanner.adapters", "sarplanner.wire", SITL),
    "mavsdk": ("sarplanner.adapters",),
    "rerun": ("sarplanner.adapters",),
    "matplotlib": ("sarplanner.adapters",),
    "fastapi": ("sarplanner.adapters",),  # the operator API (adapters/http_api.py)
    "uvicorn": ("sarplanner.adapters",),
}


def _within(module: str, prefix: str) -> bool:
    if prefix == "sarplanner":  # the root package itself, not everything under it
        return module == prefix
    return module == prefix or module.startswith(prefix + ".")


def _layer_of(module: str) -> tuple[int, str] | None:
    """(row in LAYERS, layer name) of a sarplanner module, None if it belongs to none."""
    for rank, row in enumerate(LAYERS):
        for prefix in row:
            if _within(module, prefix):
                return rank, prefix
    return None


def _module_name(path: str) -> tuple[str, bool]:
    """``sarplanner/a/b.py`` -> (``sarplanner.a.b``, False); ``.../__init__.py`` -> (package, True)."""
    parts = list(Path(path).with_suffix("").parts)
    if parts[-1] == "__init__":
        return ".".join(parts[:-1]), True
    return ".".join(parts), False


def _imports(path: str, source: str) -> list[tuple[int, str, str]]:
    """(line, imported module, imported module or ``module.name`` of a from-import) for every
    import in ``source``, relative ones made absolute."""
    module, is_package = _module_name(path)
    package = module.split(".") if is_package else module.split(".")[:-1]
    found = []
    for node in ast.walk(ast.parse(source, filename=path)):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                up = node.level - 1
                base = package[: len(package) - up] if up <= len(package) else []
                if not base:
                    found.append((node.lineno, "." * node.level + (node.module or ""), ""))
                    continue
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            found += [(node.lineno, target, f"{target}.{a.name}") for a in node.names]
    return found


def _is_ours(module: str) -> bool:
    return _within(module, SITL) or module == "sarplanner" or module.startswith("sarplanner.")


def layering_violations(sources: dict[str, str]) -> list[str]:
    """Every import between layers that breaks the rules above, as ``path:line what``; ``sources``
    maps a path relative to the repository (``sarplanner/core/grid.py``) to its text."""
    bad = []
    for path, source in sorted(sources.items()):
        module, _ = _module_name(path)
        in_sitl = _within(module, SITL)
        own = None if in_sitl else _layer_of(module)
        if not in_sitl and own is None:
            bad.append(f"{path}: {module} belongs to no layer (add it to LAYERS)")
            continue
        for line, target, member in _imports(path, source):
            if target.startswith("."):
                bad.append(f"{path}:{line} relative import {target} reaches above the top package")
                continue
            if not _is_ours(target) and not _is_ours(member):
                allowed = EDGE_LIBRARIES.get(target.split(".")[0])
                if allowed is not None and not any(_within(module, p) for p in allowed):
                    bad.append(f"{path}:{line} {module} imports {target}: only {', '.join(allowed)} do")
                continue  # other libraries: the no-I/O tests above look at those
            if target == "sarplanner" and _layer_of(member):
                target = member  # ``from sarplanner import core`` imports sarplanner.core
            where = f"{path}:{line} {module} imports {target}"
            if in_sitl:
                if not (_within(target, SITL) or any(_within(target, p) for p in SITL_MAY_IMPORT)):
                    bad.append(f"{where}: sitl imports only {', '.join(SITL_MAY_IMPORT)} of sarplanner")
                continue
            if _within(target, SITL):
                if not any(_within(module, p) for p in SITL_IMPORTED_BY):
                    bad.append(f"{where}: only {', '.join(SITL_IMPORTED_BY)} start the bundled fake fleet")
                continue
            theirs = _layer_of(target)
            assert own is not None  # outside sitl a module without a layer was reported above
            if theirs is None:
                bad.append(f"{where}: {target} belongs to no layer")
            elif (own[1], theirs[1]) == ("sarplanner.service", "sarplanner.adapters") and not any(
                    _within(module, p) for p in SERVICE_WIRING):
                bad.append(f"{where}: the service picks adapters only in {', '.join(SERVICE_WIRING)}")
            elif theirs[1] != own[1] and theirs[0] >= own[0]:
                direction = "up" if theirs[0] > own[0] else "sideways"
                bad.append(f"{where}: points {direction} ({own[1]} -> {theirs[1]})")
    return list(dict.fromkeys(bad))  # once per statement, not once per imported name


def _repository_sources() -> dict[str, str]:
    files = sorted((REPO / "sarplanner").rglob("*.py")) + sorted((REPO / SITL).rglob("*.py"))
    return {p.relative_to(REPO).as_posix(): p.read_text(encoding="utf-8") for p in files}


def test_every_import_between_layers_points_down():
    sources = _repository_sources()
    assert "sarplanner/vehicle_port.py" in sources and "sitl/vehicle.py" in sources
    assert layering_violations(sources) == []


def test_layering_check_catches_planted_violations():
    planted = {
        "sarplanner/core/ok.py": "import numpy\nfrom sarplanner.errors import SarplannerError\n",
        "sarplanner/core/up.py": "def f():\n    from sarplanner.service import runtime\n",
        "sarplanner/planning/side.py": "import sarplanner.sources.datum\n",
        "sarplanner/adapters/mavlink/rel.py": "from ...service.vehicle_watch import watch\n",
        "sarplanner/adapters/mavlink/sim.py": "from sitl.fleet import Fleet\n",
        "sarplanner/service/runtime.py": "from sarplanner.adapters.mavlink import link\n",  # down, not wiring
        "sarplanner/service/node_runtime.py": "from sarplanner.adapters.mavlink import peers\n",  # wiring: fine
        "sarplanner/mission.py": "import numpy\nimport matplotlib.pyplot\n",
        "sarplanner/adapters/rerun.py": "import rerun\nimport sarplanner.adapters.summary_png\n",  # fine
        "sarplanner/service/launch.py": "from sitl.fleet import Fleet\n",  # the composition root: fine
        "sarplanner/newthing.py": "",
        "sitl/v.py": "from sarplanner.core import grid\nfrom sarplanner.wire import signing\n"
                     "from sarplanner import mission\n",
        "sitl/deep.py": "from ....x import y\n",
        "sitl/rec.py": "import rerun\nfrom pymavlink import mavutil\n",  # the codec: fine
        "sarplanner/wire/frames.py": "from pymavlink.dialects.v20 import ardupilotmega\n",  # fine
    }
    assert layering_violations(planted) == [
        "sarplanner/adapters/mavlink/rel.py:1 sarplanner.adapters.mavlink.rel imports "
        "sarplanner.service.vehicle_watch: points up (sarplanner.adapters -> sarplanner.service)",
        "sarplanner/adapters/mavlink/sim.py:1 sarplanner.adapters.mavlink.sim imports sitl.fleet: only "
        "sarplanner.cli, sarplanner.service.launch, sarplanner.service.bundled start the bundled fake fleet",
        "sarplanner/core/up.py:2 sarplanner.core.up imports sarplanner.service: "
        "points up (sarplanner.core -> sarplanner.service)",
        "sarplanner/mission.py:2 sarplanner.mission imports matplotlib.pyplot: only sarplanner.adapters do",
        "sarplanner/newthing.py: sarplanner.newthing belongs to no layer (add it to LAYERS)",
        "sarplanner/planning/side.py:1 sarplanner.planning.side imports sarplanner.sources.datum: "
        "points sideways (sarplanner.planning -> sarplanner.sources)",
        "sarplanner/service/runtime.py:1 sarplanner.service.runtime imports sarplanner.adapters.mavlink: the "
        "service picks adapters only in sarplanner.service.launch, sarplanner.service.node_runtime",
        "sitl/deep.py:1 relative import ....x reaches above the top package",
        "sitl/rec.py:1 sitl.rec imports rerun: only sarplanner.adapters do",
        "sitl/v.py:3 sitl.v imports sarplanner.mission: sitl imports only sarplanner.core, sarplanner.wire, "
        "sarplanner.child_processes of sarplanner",
    ]


def test_adapters_load_neither_the_service_nor_the_fake_autopilots():
    # at run time too: a vehicle link must work where only the planner is installed
    adapters = ["sarplanner.adapters.mavlink.link", "sarplanner.adapters.mavsdk"]
    report = _probe(adapters, forbidden=["sarplanner.service", SITL])
    assert report[adapters[0]] is not None and report[adapters[1]] is not None
    assert report[adapters[-1]] == {}  # after importing both
    assert _probe(["sarplanner.service.bundled"], forbidden=[SITL])["sarplanner.service.bundled"]  # sees it


def test_shared_formats_and_the_vehicle_port_import_the_standard_library_and_lower_layers_only():
    sources = _repository_sources()
    checked = []
    for path, source in sources.items():
        module, _ = _module_name(path)
        if module not in STDLIB_ONLY:
            continue
        checked.append(module)
        own = _layer_of(module)
        assert own is not None, f"{module} belongs to no layer"
        for line, target, member in _imports(path, source):
            top = target.split(".")[0]
            if top in sys.stdlib_module_names or top == "__future__":
                continue
            theirs = _layer_of(member) or _layer_of(target)
            assert theirs is not None and theirs[0] < own[0], f"{path}:{line} imports {target}"
    assert sorted(checked) == sorted(STDLIB_ONLY)
