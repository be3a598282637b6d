"""The cache of tiny-image stores: reuse keeps saying what it left out; where the cache
lives: $TINYPLACES_CACHE, else $XDG_CACHE_HOME/tinyplaces, else ~/.cache/tinyplaces."""

import numpy as np
import pytest
from PIL import Image

from tinyplaces.datasets import FrameIndex
from tinyplaces.datasets._sources import FrameSkippedWarning
from tinyplaces.preprocessing.cache import cache_dir
from tinyplaces.preprocessing.cache import cached_tiny_images as tiny_images


def test_a_reused_store_still_warns_of_frames_it_could_not_decode(tmp_path):
    files = []
    for i in range(4):
        f = tmp_path / f"{i}.png"
        Image.new("L", (64, 48), 50 * i).save(f)
        files.append(str(f))
    (tmp_path / "1.png").write_bytes(b"not an image")
    index = FrameIndex({"source": files, "label": ["CR", "CR", "KT", "KT"]})
    cache = tmp_path / "cache"
    with pytest.warns(FrameSkippedWarning, match="1.png"):
        first, kept = tiny_images(index, cache)
    with pytest.warns(FrameSkippedWarning, match="1 frames could not be decoded when the "
                                                  "cached tiny-image store"):
        again, kept_again = tiny_images(index, cache)
    np.testing.assert_array_equal(first, again)
    assert len(kept_again) == 3 and len(kept_again.skipped) == 1


def test_cache_dir_follows_tinyplaces_cache_then_xdg_then_home(tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.setenv("TINYPLACES_CACHE", str(tmp_path / "mine"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == tmp_path / "mine" and (tmp_path / "mine").is_dir()
    monkeypatch.setenv("TINYPLACES_CACHE", "")                     # empty: not set
    assert cache_dir() == tmp_path / "xdg" / "tinyplaces"
    monkeypatch.delenv("TINYPLACES_CACHE")
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert cache_dir() == tmp_path / "home" / ".cache" / "tinyplaces"
    assert (tmp_path / "home" / ".cache" / "tinyplaces").is_dir()
    monkeypatch.setenv("TINYPLACES_CACHE", "~/elsewhere")           # ~ is expanded
    assert cache_dir() == tmp_path / "home" / "elsewhere"
