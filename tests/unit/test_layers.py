"""Import layering (docs/architecture.md), checked by parsing imports with ast.

* The simulator must not use the companion's estimator, controller, guidance or core (it could cheat).
* flightctl imports sitl only in the in-process runners (simulate.py, simulate_mavlink.py), the API and the CLI.
* Nothing below the runners reads the wall clock or opens sockets; the flight session (flightctl/session)
  does no I/O at all: it imports neither the clock, sockets, select nor flightctl.io.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
FORBIDDEN_FOR_SITL = ("flightctl.estimation", "flightctl.control", "flightctl.guidance", "flightctl.core",
                      "flightctl.study", "flightctl.simulate")
MAY_IMPORT_SITL = {"flightctl/simulate.py", "flightctl/simulate_mavlink.py", "flightctl/cli.py", "flightctl/api.py"}
PURE = ("flightctl/estimation", "flightctl/control", "flightctl/guidance", "flightctl/safety",
        "flightctl/core.py", "flightctl/frames.py", "flightctl/types.py", "flightctl/metrics.py",
        "flightctl/mavlink", "flightctl/session")
CLOCK_OR_IO = ("time", "socket", "select", "selectors", "asyncio", "threading", "datetime", "sys")


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def _files(sub: str):
    p = ROOT / sub
    return [p] if p.is_file() else sorted(p.rglob("*.py"))


def test_sitl_does_not_use_the_companion_brain():
    for f in _files("sitl"):
        bad = [m for m in _imports(f) if m.startswith(FORBIDDEN_FOR_SITL)]
        assert not bad, f"{f.relative_to(ROOT)} imports {bad}"


def test_flightctl_imports_sitl_only_in_the_runner():
    for f in _files("flightctl"):
        rel = str(f.relative_to(ROOT))
        if rel in MAY_IMPORT_SITL:
            continue
        bad = [m for m in _imports(f) if m == "sitl" or m.startswith("sitl.")]
        assert not bad, f"{rel} imports {bad}"


def test_pure_layers_read_no_clock_and_open_no_sockets():
    for sub in PURE:
        for f in _files(sub):
            bad = [m for m in _imports(f) if m.split(".")[0] in CLOCK_OR_IO]
            assert not bad, f"{f.relative_to(ROOT)} imports {bad}"


def test_the_flight_session_imports_no_io():
    for f in _files("flightctl/session"):
        bad = [m for m in _imports(f) if m.startswith("flightctl.io") or m.split(".")[0] in ("os", "pathlib", "io")]
        assert not bad, f"{f.relative_to(ROOT)} imports {bad}"
