"""Architecture rules of sitl, checked on the source: layers, and who may open sockets or read the clock."""

from __future__ import annotations

import ast
from pathlib import Path

SITL = Path(__file__).resolve().parents[2] / "sitl"
FORBIDDEN_FLIGHTCTL = ("flightctl.estimation", "flightctl.control", "flightctl.core", "flightctl.guidance",
                       "flightctl.simulate", "flightctl.study", "flightctl.safety")
IO_MODULES = {"socket", "selectors", "time", "threading", "signal", "subprocess", "asyncio"}
IO_ALLOWED = {"server.py": {"socket", "selectors", "time", "threading"}, "cli.py": {"signal"}}
CLOCK_CALLS = {"time", "monotonic", "perf_counter", "time_ns", "monotonic_ns"}


def imports(tree):
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name
        elif isinstance(node, ast.ImportFrom) and node.module:
            yield node.module


def test_sitl_never_imports_the_companions_estimator_or_controller():
    for path in SITL.glob("*.py"):
        for name in imports(ast.parse(path.read_text())):
            assert not name.startswith(FORBIDDEN_FLIGHTCTL), f"{path.name} imports {name}"


def test_only_the_server_opens_sockets_or_reads_the_clock():
    for path in SITL.glob("*.py"):
        tree = ast.parse(path.read_text())
        io = {n.split(".")[0] for n in imports(tree)} & IO_MODULES
        assert io <= IO_ALLOWED.get(path.name, set()), f"{path.name} imports {sorted(io)}"
        if path.name != "server.py":
            for node in ast.walk(tree):
                if isinstance(node, ast.Attribute) and node.attr in CLOCK_CALLS and \
                        isinstance(node.value, ast.Name) and node.value.id in ("time", "datetime"):
                    raise AssertionError(f"{path.name} reads the wall clock ({node.value.id}.{node.attr})")
