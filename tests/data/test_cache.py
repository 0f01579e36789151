import warnings

import numpy as np
import pytest
import torch

from safemap_geo.data import SynthRoad
from safemap_geo.data.cache import SampleCache


def _sample(rng):
    images = rng.integers(0, 255, size=(2, 8, 12, 3), dtype=np.uint8)
    pts = [rng.normal(size=(5, 2)).astype(np.float32), rng.normal(size=(3, 2)).astype(np.float32)]
    return images, pts, np.array([0, 2], np.int64)


def test_roundtrip_and_atomic_files(tmp_path):
    cache = SampleCache(tmp_path, {"a": 1})
    images, pts, labels = _sample(np.random.default_rng(0))
    path = cache.save("train", 3, images, pts, labels)
    assert path.exists() and not list(path.parent.glob("*.tmp"))
    got = cache.load("train", 3)
    assert np.array_equal(got[0], images) and np.array_equal(got[2], labels)
    assert all(np.array_equal(a, b) for a, b in zip(got[1], pts))
    assert cache.load("train", 4) is None
    assert SampleCache(tmp_path, {"a": 2}).path("train", 3) != path  # other configs never share entries


@pytest.mark.parametrize("damage", ["truncate", "flip", "garbage"])
def test_corrupt_entry_is_detected_and_removed(tmp_path, damage):
    cache = SampleCache(tmp_path, {"a": 1})
    path = cache.save("val", 0, *_sample(np.random.default_rng(1)))
    raw = bytearray(path.read_bytes())
    if damage == "truncate":
        raw = raw[: len(raw) // 2]
    elif damage == "flip":
        i = raw.index(b"images.npy") + 200  # inside the image payload
        raw[i] ^= 0xFF
    else:
        raw = b"not a zip file"
    path.write_bytes(bytes(raw))
    with pytest.warns(UserWarning, match="corrupt"):
        assert cache.load("val", 0) is None
    assert not path.exists()


def test_bad_config():
    with pytest.raises(ValueError, match="JSON"):
        SampleCache("/tmp", {"a": object()})


def test_dataset_uses_cache_and_rerenders_corrupt_entries(tmp_path, monkeypatch):
    ds = SynthRoad("train", 2, image_size=(32, 64), cache_dir=tmp_path)
    first = ds[1]
    path = ds.cache.path("train", 1)
    assert path.exists()

    fresh = SynthRoad("train", 2, image_size=(32, 64), cache_dir=tmp_path)
    monkeypatch.setattr(
        type(fresh.renderer), "render", lambda *a, **k: (_ for _ in ()).throw(AssertionError("rendered"))
    )
    hit = fresh[1]  # served from disk: rendering would raise
    assert torch.equal(hit["images"], first["images"])
    monkeypatch.undo()

    path.write_bytes(path.read_bytes()[:100])  # a truncated entry
    again = SynthRoad("train", 2, image_size=(32, 64), cache_dir=tmp_path)
    with pytest.warns(UserWarning, match="corrupt"):
        healed = again[1]
    assert torch.equal(healed["images"], first["images"])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert torch.equal(again[1]["images"], first["images"])  # rewritten, valid again


def test_cache_key_depends_on_options(tmp_path):
    a = SynthRoad("train", 1, image_size=(32, 64), cache_dir=tmp_path)
    b = SynthRoad("train", 1, image_size=(32, 64), cache_dir=tmp_path, occluders=False)
    c = SynthRoad("train", 1, image_size=(32, 48), cache_dir=tmp_path)
    assert len({a.cache.tag, b.cache.tag, c.cache.tag}) == 3


class _Payload:
    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def test_entry_with_pickled_objects_is_never_unpickled(tmp_path):
    """A cache entry is data: an object array (a pickle) is refused as corrupt, and its code never runs."""
    cache = SampleCache(tmp_path / "cache", {"a": 1})
    path = cache.path("train", 0)
    path.parent.mkdir(parents=True)
    marker = tmp_path / "marker"
    images, pts, labels = _sample(np.random.default_rng(2))
    evil = np.empty(1, dtype=object)
    evil[0] = _Payload(marker)
    np.savez(path, images=images, pts=pts[0], offsets=np.array([0, 5]), labels=labels, sha256=evil)
    with pytest.warns(UserWarning, match="corrupt"):
        assert cache.load("train", 0) is None
    assert not marker.exists() and not path.exists()


def test_a_bounded_cache_removes_the_least_recently_used_entries(tmp_path, monkeypatch):
    import os

    from safemap_geo.data.cache import LOW_WATER

    images = np.zeros((2, 8, 8, 3), np.uint8)
    probe = SampleCache(tmp_path / "probe", {"v": 1})
    size = probe.save("train", 0, images, [], np.zeros(0, np.int64)).stat().st_size
    cache = SampleCache(tmp_path / "c", {"v": 1}, max_bytes=10 * size)
    for i in range(10):
        cache.save("train", i, images, [], np.zeros(0, np.int64))
        os.utime(cache.path("train", i), (1000 + i, 1000 + i))
    assert cache.load("train", 0) is not None  # read: entry 0 becomes the most recently used
    scans = []
    listing = cache._entries
    monkeypatch.setattr(cache, "_entries", lambda: scans.append(1) or listing())
    cache.save("train", 10, images, [], np.zeros(0, np.int64))  # over the bound: 1 and 2 are the oldest
    assert [cache.path("train", i).exists() for i in range(11)] == [True, False, False] + [True] * 8
    assert sum(p.stat().st_size for p in (tmp_path / "c").rglob("*.npz")) <= LOW_WATER * 10 * size
    cache.save("train", 11, images, [], np.zeros(0, np.int64))  # back under the bound: no listing
    assert len(scans) == 1 and cache.path("train", 11).exists()
    with pytest.raises(ValueError, match="max_bytes"):
        SampleCache(tmp_path, {"v": 1}, max_bytes=0)


def test_synthroad_passes_the_cache_bound(tmp_path):
    from safemap_geo.data import SynthRoad

    ds = SynthRoad("val", 1, image_size=(32, 64), cache_dir=tmp_path, cache_max_gb=0.5)
    assert ds.cache.max_bytes == 2**29
    with pytest.raises(ValueError, match="cache_max_gb"):
        SynthRoad("val", 1, image_size=(32, 64), cache_dir=tmp_path, cache_max_gb=-1)


def test_roundtrip_with_depth_and_its_checksum(tmp_path):
    cache = SampleCache(tmp_path, {"a": 1})
    images, pts, labels = _sample(np.random.default_rng(3))
    depth = np.random.default_rng(4).uniform(0, 60, size=(2, 2, 3)).astype(np.float32)
    path = cache.save("train", 0, images, pts, labels, depth)
    got = cache.load("train", 0)
    assert got.depth.dtype == np.float16 and np.array_equal(got.depth, depth.astype(np.float16))
    assert cache.load("train", 0) is not None and cache.save("train", 1, images, pts, labels) is not None
    assert cache.load("train", 1).depth is None  # an entry written without depth
    with np.load(path) as z:  # the same entry with other depths under the old checksum
        arrays = {k: z[k] for k in z.files}
    arrays["depth"] = arrays["depth"] + np.float16(1.0)
    with open(path, "wb") as f:
        np.savez(f, **arrays)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert cache.load("train", 0) is None
    with pytest.raises(ValueError, match="depth"):
        cache.save("train", 2, images, pts, labels, np.zeros((3, 2, 3)))
