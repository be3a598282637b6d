"""scan_tar / read_frame_bytes: what a tar holds besides whole members (cut off, links,
an early end), and links to nothing."""

import os
import tarfile
import threading

import numpy as np
import pytest
from cold_tree import write_tar

from tinyplaces.datasets._sources import read_frame_bytes, scan_tar


def _python_sees(path):
    with tarfile.open(path) as tf:
        return len(tf.getmembers())


def test_a_tar_that_ends_early_says_so(tmp_path):
    path = tmp_path / "a.tar"
    offsets = write_tar(path, [(f"f{i}.jpeg", bytes([i]) * 700) for i in range(4)])
    blob = path.read_bytes()
    assert scan_tar(path).ends_early == "" and len(scan_tar(path).members) == 4
    cuts = {
        "at a member boundary": offsets[2],
        "inside a header": offsets[2] + 100,
        "right after the last member's data": offsets[3] + 512 + 1024,
    }
    for how, cut in cuts.items():
        cut_path = tmp_path / f"{how}.tar"
        cut_path.write_bytes(blob[:cut])
        # Python's tarfile reads it as a shorter tar, without a word
        assert _python_sees(cut_path) == (2 if cut < offsets[3] else 4), how
        tmap = scan_tar(cut_path)
        assert "the two zero blocks that end a tar are missing after" in tmap.ends_early, how
        assert "cut off" in tmap.ends_early
    cut_path = tmp_path / "inside data.tar"
    cut_path.write_bytes(blob[:offsets[3] + 512 + 100])
    tmap = scan_tar(cut_path)
    assert tmap.truncated == {"f3.jpeg"} and len(tmap.members) == 3
    assert tmap.ends_early == "it is cut off inside its last member, f3.jpeg"
    damaged = bytearray(blob)
    damaged[offsets[2]:offsets[2] + 512] = b"\xff" * 512  # a header overwritten
    cut_path.write_bytes(bytes(damaged))
    assert scan_tar(cut_path).ends_early
    with pytest.raises(FileNotFoundError, match=r"no member f3.jpeg in .*\(.* ends early: "):
        read_frame_bytes(str(tmp_path / "at a member boundary.tar"), "f3.jpeg")


def test_links_in_a_tar_are_listed_and_not_followed(tmp_path):
    path = tmp_path / "links.tar"
    write_tar(path, [("d/a.jpeg", b"abc"), ("d/b.jpeg", ("hard", "d/a.jpeg")),
                      ("d/c.jpeg", ("sym", "a.jpeg"))])
    tmap = scan_tar(path)
    assert set(tmap.members) == {"d/a.jpeg"} and tmap.ends_early == ""
    assert tmap.links == {"d/b.jpeg": "a hard link to d/a.jpeg",
                          "d/c.jpeg": "a symbolic link to a.jpeg"}
    with pytest.raises(OSError, match=r"d/c.jpeg of .* is a symbolic link to a.jpeg: links "
                                      "in a tar are not followed"):
        read_frame_bytes(str(path), "d/c.jpeg")


def test_a_link_to_nothing_is_named_when_read(tmp_path):
    (tmp_path / "gone.jpeg").symlink_to(tmp_path / "nowhere.jpeg")
    with pytest.raises(FileNotFoundError, match=r"gone.jpeg is a symbolic link to .*"
                                                r"nowhere.jpeg, which does not exist"):
        read_frame_bytes(str(tmp_path / "gone.jpeg"))


def test_a_file_is_read_whole_whatever_its_size_and_its_reads(tmp_path, monkeypatch):
    rng = np.random.default_rng(0)
    for n in (0, 1, 4095, 42_000, 300_001):
        path = tmp_path / f"f{n}.jpeg"
        path.write_bytes(rng.bytes(n))
        assert read_frame_bytes(path) == path.read_bytes()
    # short reads of a regular file (a network file system's) are read on to the end
    real_read = os.read
    monkeypatch.setattr(os, "read", lambda fd, n: real_read(fd, min(n, 7)))
    assert read_frame_bytes(path) == path.read_bytes()
    monkeypatch.undo()
    # no file descriptor is left open, by a read or by a failure
    if os.path.isdir("/proc/self/fd"):
        before = len(os.listdir("/proc/self/fd"))
        for _ in range(20):
            read_frame_bytes(path)
            with pytest.raises(IsADirectoryError):
                read_frame_bytes(tmp_path)
        assert len(os.listdir("/proc/self/fd")) == before
    # a pipe has no size and gives its bytes in short reads: read on to the end
    if hasattr(os, "mkfifo"):
        fifo = tmp_path / "pipe.jpeg"
        os.mkfifo(fifo)
        blob = rng.bytes(200_000)
        writer = threading.Thread(target=fifo.write_bytes, args=(blob,))
        writer.start()
        assert read_frame_bytes(fifo) == blob
        writer.join()
    # a folder is named in the error, as open() names it
    with pytest.raises(IsADirectoryError, match="Is a directory: .*sub"):
        (tmp_path / "sub").mkdir()
        read_frame_bytes(tmp_path / "sub")
