import platform
import sys

from safemap_geo.utils import memory


def test_release_free_memory_finds_malloc_trim_on_glibc_and_is_a_noop_elsewhere(monkeypatch):
    result = memory.release_free_memory()
    assert isinstance(result, bool)
    if sys.platform.startswith("linux") and platform.libc_ver()[0] == "glibc":
        assert memory._LIBC is not None and hasattr(memory._LIBC, "malloc_trim")
    monkeypatch.setattr(memory.sys, "platform", "darwin")
    assert memory.release_free_memory() is False
