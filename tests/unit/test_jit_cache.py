"""A numba cache index that older code wrote, naming a module that no longer exists, must not break a
kernel: flightctl.jit deletes an unreadable index and the kernel recompiles."""

from __future__ import annotations

import importlib.util
import pickle
import sys

import pytest

from flightctl import jit as fjit


@pytest.mark.skipif(not fjit._NUMBA, reason="numba is not installed")
def test_an_index_naming_a_removed_module_recompiles(tmp_path, monkeypatch):
    src = tmp_path / "kernel_mod_for_cache_test.py"
    src.write_text("def twice(x):\n    return 2.0 * x\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    spec = importlib.util.spec_from_file_location("kernel_mod_for_cache_test", src)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    sys.modules["kernel_mod_for_cache_test"] = mod
    try:
        first = fjit.jit(mod.twice)
        assert first(3.0) == 6.0                        # compiles and writes the cache index
        cache_file = first._cache._cache_file
        index = cache_file._index_path
        # an index as older code would leave it: numba's version, then a pickle naming a removed module
        with open(index, "wb") as f:
            pickle.dump(cache_file._version, f, protocol=-1)
            f.write(b"cflightctl_removed_module_xyz\nThing\n.")
        with pytest.raises(ModuleNotFoundError):       # what numba itself does with such an index
            cache_file._load_index()
        again = fjit.jit(mod.twice)                     # flightctl.jit drops it ...
        assert again(4.0) == 8.0                        # ... and the kernel recompiles
    finally:
        sys.modules.pop("kernel_mod_for_cache_test", None)
