"""The layers of flightctl and sitl (docs/architecture.md §1), checked on the source with ast: one test per rule.

* Each layer imports only the layers below it (:data:`MAY_IMPORT`): estimation, control and guidance never
  import one another; the codec imports no control; the bottom layer (types, frames, model, compiled) never
  points back up.
* Sockets, ``select`` and the wall clock only in ``flightctl/io`` and the CLI: everything else is given its
  time, so that replay and lockstep run the same code.
* The flight session does no I/O (no ``flightctl.io``, no files, no ``sys``).
* The replay drivers are not the live companion: they and it share only their base, ``flightctl/driver.py``.
* The pure layers (maths, core, protocol, session) import no clock, socket, thread or ``sys``.
* The simulator never uses the companion's estimator, controller, guidance, core, safety or session (it
  could cheat), and flightctl imports sitl only in the in-process runners, the API and the CLI.
* In sitl, only ``server.py`` opens sockets or reads the clock (``cli.py`` takes signals).

Imports inside functions count, as do ``from flightctl import x`` and relative imports.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

#: the bottom layer: types, conventions, the shared vehicle model, their compiled twins, the params
BASE = {"types", "frames", "model", "compiled", "jit", "frozen", "config", "records"}
#: the flightctl units each layer may import (besides itself); a unit not listed here is a driver
#: (io, logs, driver, companion, replay, simulate*, study, plots, api, cli, campaign, identify) and may import any
MAY_IMPORT = {
    "types": set(), "frames": set(), "model": set(), "jit": set(), "frozen": set(), "config": set(),
    "records": set(),
    "compiled": {"frames", "jit"},
    # the mathematics: pure functions over the bottom layer, none importing another
    "estimation": BASE, "control": BASE, "guidance": BASE, "safety": BASE, "metrics": BASE, "autopilots": BASE,
    "core": BASE | {"estimation", "control", "guidance"},
    # the protocol: bytes <-> typed samples, events and setpoints; the autopilots' MAVLink rules
    "mavlink": BASE | {"autopilots"},
    "session": BASE | {"estimation", "control", "guidance", "safety", "metrics", "autopilots", "core", "mavlink"},
}
#: modules that open sockets, wait on descriptors or read the wall clock
IO_MODULES = {"socket", "select", "selectors", "asyncio", "time"}
#: wall-clock reads through a module attribute (time.monotonic(), datetime.datetime.now(), date.today() ...)
CLOCK_CALLS = {"time", "time_ns", "monotonic", "monotonic_ns", "perf_counter", "perf_counter_ns", "sleep",
               "now", "utcnow", "today"}
MAY_USE_IO = ("flightctl/io/", "flightctl/cli.py")
PURE = ("flightctl/estimation", "flightctl/control", "flightctl/guidance", "flightctl/safety",
        "flightctl/autopilots", "flightctl/core.py", "flightctl/frames.py", "flightctl/types.py",
        "flightctl/model.py", "flightctl/compiled.py", "flightctl/metrics.py", "flightctl/mavlink",
        "flightctl/session")
CLOCK_OR_IO = ("time", "socket", "select", "selectors", "asyncio", "threading", "datetime", "sys")
FORBIDDEN_FOR_SITL = ("flightctl.estimation", "flightctl.control", "flightctl.guidance", "flightctl.core",
                      "flightctl.study", "flightctl.simulate", "flightctl.safety", "flightctl.session",
                      "flightctl.companion")
MAY_IMPORT_SITL = {"flightctl/simulate.py", "flightctl/simulate_mavlink.py", "flightctl/cli.py", "flightctl/api.py"}
SITL_IO_MODULES = {"socket", "selectors", "select", "time", "threading", "signal", "subprocess", "asyncio"}
SITL_IO_ALLOWED = {"server.py": {"socket", "selectors", "time", "threading"}, "cli.py": {"signal"}}


def _package(path: Path) -> str:
    """The package a module file belongs to (what a relative import starts from)."""
    return ".".join(path.relative_to(ROOT).with_suffix("").parts[:-1])


def imports(path: Path) -> set[str]:
    """Every module ``path`` imports, absolute, with ``from a import b`` also giving ``a.b``."""
    tree = ast.parse(path.read_text(), filename=str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                pkg = _package(path).split(".")
                pkg = pkg[:len(pkg) - node.level + 1]
                base = ".".join(pkg + ([base] if base else []))
            names.add(base)
            names.update(f"{base}.{a.name}" for a in node.names)
    return names


def _unit(module: str) -> str | None:
    """The flightctl unit (top-level module or subpackage) of a module name, or None outside flightctl."""
    parts = module.split(".")
    if parts[0] != "flightctl" or len(parts) < 2:
        return None
    name = parts[1]
    return name if (ROOT / "flightctl" / name).is_dir() or (ROOT / "flightctl" / f"{name}.py").is_file() else None


def files(sub: str) -> list[Path]:
    p = ROOT / sub
    return [p] if p.is_file() else sorted(p.rglob("*.py"))


def _rel(path: Path) -> str:
    return str(path.relative_to(ROOT))


def wall_clock_reads(path: Path) -> list[str]:
    """``module.attr`` wall-clock reads (``time.monotonic``, ``datetime.now`` ...) and ``from time import sleep``."""
    tree = ast.parse(path.read_text(), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and node.attr in CLOCK_CALLS:
            v = node.value
            base = v.id if isinstance(v, ast.Name) else (v.attr if isinstance(v, ast.Attribute) else None)
            if base in ("time", "datetime", "date"):
                found.append(f"{base}.{node.attr}")
        elif isinstance(node, ast.ImportFrom) and node.module in ("time", "datetime"):
            found += [f"from {node.module} import {a.name}" for a in node.names if a.name in CLOCK_CALLS]
    return found


def test_the_table_names_every_unit_it_constrains():
    for unit, allowed in MAY_IMPORT.items():
        for name in {unit} | allowed:
            assert _unit(f"flightctl.{name}") == name, f"no flightctl.{name}"


@pytest.mark.parametrize("unit", sorted(MAY_IMPORT))
def test_each_layer_imports_only_the_layers_below_it(unit):
    where = ROOT / "flightctl" / unit
    for f in files(str((where if where.is_dir() else where.with_suffix(".py")).relative_to(ROOT))):
        above = sorted({u for m in imports(f) if (u := _unit(m)) and u != unit} - MAY_IMPORT[unit])
        assert not above, (f"{_rel(f)} imports flightctl.{above} "
                           f"(the {unit} layer may import only {sorted(MAY_IMPORT[unit])})")


@pytest.mark.parametrize("lower, upper", [("estimation", "control"), ("mavlink", "control"),
                                          ("guidance", "control"), ("compiled", "control"),
                                          ("compiled", "guidance"), ("control", "estimation"),
                                          ("types", "control"), ("frames", "control")])
def test_named_rules_of_the_layering(lower, upper):
    # the rules the layering was rebuilt for, spelled out (the table above implies them)
    assert upper not in MAY_IMPORT[lower]
    target = ROOT / "flightctl" / lower
    for f in files(str((target if target.is_dir() else target.with_suffix(".py")).relative_to(ROOT))):
        assert not any(_unit(m) == upper for m in imports(f)), f"{_rel(f)} imports flightctl.{upper}"


def test_sockets_select_and_the_wall_clock_only_in_io_and_the_cli():
    bad = []
    for f in files("flightctl"):
        rel = _rel(f)
        if rel.startswith(MAY_USE_IO):
            continue
        io = sorted({m.split(".")[0] for m in imports(f)} & IO_MODULES)
        clock = wall_clock_reads(f)
        if io or clock:
            bad.append(f"{rel}: {io + clock}")
    assert not bad, ("only flightctl/io (flightctl.io.clock) may open sockets, wait or read the clock:\n"
                     + "\n".join(bad))


def test_pure_layers_read_no_clock_and_open_no_sockets():
    for sub in PURE:
        for f in files(sub):
            bad = [m for m in imports(f) if m.split(".")[0] in CLOCK_OR_IO]
            assert not bad, f"{_rel(f)} imports {bad}"


def test_the_replay_drivers_are_not_the_live_companion():
    # the replays and the live driver share their base (flightctl/driver.py), and only it: a replay carries no
    # link, wall clock or .tlog, and the base knows neither kind of driver
    for rel, banned in (("flightctl/replay/driver.py", {"companion"}), ("flightctl/driver.py", {"companion", "replay"})):
        bad = sorted(m for m in imports(ROOT / rel) if _unit(m) in banned)
        assert not bad, f"{rel} imports {bad}"


def test_the_flight_session_imports_no_io():
    for f in files("flightctl/session"):
        bad = [m for m in imports(f) if m.startswith("flightctl.io") or m.split(".")[0] in ("os", "pathlib", "io")]
        assert not bad, f"{_rel(f)} imports {bad}"


def test_sitl_does_not_use_the_companion_brain():
    for f in files("sitl"):
        bad = [m for m in imports(f) if m.startswith(FORBIDDEN_FOR_SITL)]
        assert not bad, f"{_rel(f)} imports {bad}"


def test_flightctl_imports_sitl_only_in_the_runner():
    for f in files("flightctl"):
        rel = _rel(f)
        if rel in MAY_IMPORT_SITL:
            continue
        bad = [m for m in imports(f) if m == "sitl" or m.startswith("sitl.")]
        assert not bad, f"{rel} imports {bad}"


def test_in_sitl_only_the_server_opens_sockets_or_reads_the_clock():
    for f in files("sitl"):
        io = {m.split(".")[0] for m in imports(f)} & SITL_IO_MODULES
        assert io <= SITL_IO_ALLOWED.get(f.name, set()), f"{_rel(f)} imports {sorted(io)}"
        if f.name != "server.py":
            assert not wall_clock_reads(f), f"{_rel(f)} reads the wall clock: {wall_clock_reads(f)}"


def test_the_rules_can_fail(tmp_path, monkeypatch):
    # the checks see what they are meant to: a lazy import, a relative one, a clock read
    pkg = tmp_path / "flightctl" / "estimation"
    pkg.mkdir(parents=True)
    (tmp_path / "flightctl" / "control").mkdir()
    (tmp_path / "flightctl" / "__init__.py").write_text("")
    f = pkg / "x.py"
    f.write_text("def f():\n    from ..control import smc\n    import time\n    return time.monotonic()\n")
    monkeypatch.setattr(__import__(__name__, fromlist=["ROOT"]), "ROOT", tmp_path)
    assert "flightctl.control.smc" in imports(f)
    assert _unit("flightctl.control.smc") == "control"
    assert wall_clock_reads(f) == ["time.monotonic"]
