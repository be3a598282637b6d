import json
import os
import random
import shutil
import signal
import tarfile
import time
import warnings

import numpy as np
import pytest
from child_process import exit_code, in_child, litter, signalled_before
from cold_tree import PLACES, gray_of, jpeg_bytes, names_of, real_lists, write_real

from tinyplaces.datasets import FrameIndex, FrameSkippedWarning, load_cold
from tinyplaces.preprocessing import TinyImages, TinyStore, open_store, tinyfy

needs_shared = pytest.mark.skipif(not PLACES.is_dir(),
                                  reason="../shared/data/cold-meta is absent")


def _small_cold(root, n=30, kind="dir"):
    """One Freiburg sequence with the first n real frame names (synthetic if no shared)."""
    from cold_tree import write_sequence

    if PLACES.is_dir():
        lst = real_lists()[("freiburg", "seq1_cloudy1")]
        lines = lst.read_text().splitlines()[:n]
    else:
        lines = [f"t{1000 + i}.000000_x0.0_y0.0_a0.0.jpeg CR-A" for i in range(n)]
    names = [ln.rsplit(None, 1)[0] for ln in lines]
    return write_sequence(root / "cold-freiburg", "seq1_cloudy1", "\n".join(lines) + "\n",
                          names, kind=kind), names


def _grays(store):
    return np.rint(store.images.reshape(len(store), -1).mean(1)).astype(int)


@needs_shared
def test_real_freiburg_tar_store_round_trip(tmp_path):
    write_real(tmp_path / "cold", "freiburg", "seq1_cloudy1", "Freiburg", kind="tar")
    store = tinyfy(tmp_path / "cold", tmp_path / "store", n_jobs=2)
    assert store.built and len(store) == 1459 and store.images.dtype == np.uint8
    assert store.images.shape == (1459, 24, 32)
    # images stay aligned with the places.lst order
    assert _grays(store).tolist() == [gray_of(i) for i in range(1459)]
    lst = real_lists()[("freiburg", "seq1_cloudy1")]
    assert [m.rsplit("/", 1)[1] for m in store.index["member"]] == names_of(lst)
    back = open_store(tmp_path / "store")
    assert np.array_equal(back.images, store.images)
    assert back.index == store.index
    assert back.provenance == store.provenance
    prov = store.provenance
    assert prov["layout"] == "cold" and prov["n_frames"] == 1459
    assert prov["settings"]["fast"] is True and "Pillow" in prov["versions"]
    assert np.array_equal(TinyImages().transform(back), back.X)
    # same numbers as reading the frames directly
    assert np.array_equal(TinyImages(n_jobs=2).transform(back.index[:50]), back.X[:50])


def test_rebuilt_only_when_inputs_change(tmp_path):
    seq, names = _small_cold(tmp_path / "cold")
    s1 = tinyfy(tmp_path / "cold", tmp_path / "store", n_jobs=1)
    assert s1.built
    s2 = tinyfy(tmp_path / "cold", tmp_path / "store")
    assert not s2.built and s2.provenance["fingerprint"] == s1.provenance["fingerprint"]
    idx = load_cold(tmp_path / "cold")
    assert tinyfy(idx, tmp_path / "store2").built
    assert not tinyfy(idx, tmp_path / "store2").built  # a FrameIndex input too
    # change one frame's content (and time stamp): rebuilt, the new content is in
    frame = seq / "std_cam" / names[3]
    frame.write_bytes(jpeg_bytes(250))
    os.utime(frame, ns=(10**18, 10**18))
    s3 = tinyfy(tmp_path / "cold", tmp_path / "store")
    assert s3.built and _grays(s3)[3] == 250
    # a relabelled frame in places.lst: rebuilt with the new label
    lst = seq / "localization" / "places.lst"
    lines = lst.read_text().splitlines()
    lines[0] = lines[0].rsplit(None, 1)[0] + " KT-A"
    lst.write_text("\n".join(lines) + "\n")
    s4 = tinyfy(tmp_path / "cold", tmp_path / "store")
    assert s4.built and s4.index["label"][0] == "KT-A" and s4.index["category"][0] == "KT"
    # changed settings: rebuilt
    assert tinyfy(tmp_path / "cold", tmp_path / "store", fast=False).built
    assert tinyfy(tmp_path / "cold", tmp_path / "store", fast=False, force=True).built
    assert litter(tmp_path, "cold", "store", "store2") == []


def test_corrupt_frames_skipped_warned_recorded(tmp_path):
    seq, names = _small_cold(tmp_path / "cold", n=12)
    good = jpeg_bytes(gray_of(5))
    (seq / "std_cam" / names[5]).write_bytes(good[: len(good) // 2])  # truncated
    (seq / "std_cam" / names[7]).write_bytes(b"\xff\xd8\xff garbage")  # corrupt
    (seq / "std_cam" / names[9]).unlink()  # named in places.lst, missing
    with pytest.warns(FrameSkippedWarning) as rec:
        store = tinyfy(tmp_path / "cold", tmp_path / "store", n_jobs=2)
    messages = " ".join(str(w.message) for w in rec)
    assert names[5] in messages and names[7] in messages and names[9] in messages
    kept = [i for i in range(12) if i not in (5, 7, 9)]
    assert len(store) == 9
    assert _grays(store).tolist() == [gray_of(i) for i in kept]  # no label shifted
    assert store.index["source"].tolist() == [str((seq / "std_cam" / names[i]).resolve())
                                              for i in kept]
    reasons = {(r["member"] or r["source"]).rsplit("/", 1)[-1]: r["reason"]
               for r in store.index.skipped}
    assert "cannot decode" in reasons[names[5]] and "cannot decode" in reasons[names[7]]
    assert "missing" in reasons[names[9]]
    assert open_store(tmp_path / "store").index.skipped == store.index.skipped
    assert store.provenance["n_skipped"] == 3


def test_cut_off_tar(tmp_path):
    path, names = _small_cold(tmp_path / "cold", n=6, kind="tar")
    with tarfile.open(path) as tf:
        last = [m for m in tf.getmembers() if m.name.endswith(names[-1])][0]
    # rebuild with places.lst first so that only the last frame is cut off
    with tarfile.open(path) as tf:
        members = [(m, tf.extractfile(m).read()) for m in tf.getmembers()]
    members.sort(key=lambda mb: not mb[0].name.endswith("places.lst"))
    import io
    with tarfile.open(path, "w") as tf:
        for m, data in members:
            tf.addfile(m, io.BytesIO(data))
    blob = path.read_bytes()
    with tarfile.open(path) as tf:
        last = tf.getmember(last.name)
    path.write_bytes(blob[: last.offset_data + last.size // 2])
    with pytest.warns(FrameSkippedWarning, match="cut off"):
        store = tinyfy(tmp_path / "cold", tmp_path / "store", n_jobs=1)
    assert len(store) == 5 and _grays(store).tolist() == [gray_of(i) for i in range(5)]


def test_layouts_and_errors(tmp_path):
    (tmp_path / "photos" / "kitchen").mkdir(parents=True)
    (tmp_path / "photos" / "bath").mkdir()
    (tmp_path / "photos" / "kitchen" / "1.jpg").write_bytes(jpeg_bytes(40))
    (tmp_path / "photos" / "bath" / "1.jpg").write_bytes(jpeg_bytes(200))
    s = tinyfy(tmp_path / "photos", tmp_path / "s1")
    assert s.provenance["layout"] == "folder" and s.index["label"].tolist() == ["bath",
                                                                                 "kitchen"]
    assert _grays(s).tolist() == [200, 40]
    (tmp_path / "m.csv").write_text("path,label\nphotos/kitchen/1.jpg,KT\n")
    m = tinyfy(tmp_path / "m.csv", tmp_path / "s2")
    assert m.provenance["layout"] == "manifest" and len(m) == 1
    idx = FrameIndex({"source": [str(tmp_path / "photos" / "bath" / "1.jpg")],
                      "label": ["TL"]})
    assert tinyfy(idx, tmp_path / "s3").provenance["layout"] == "index"
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match=r"empty.*COLD root"):
        tinyfy(tmp_path / "empty", tmp_path / "s4")
    with pytest.raises(FileNotFoundError, match="does not exist"):
        tinyfy(tmp_path / "nope", tmp_path / "s4")
    (tmp_path / "precious").mkdir()
    (tmp_path / "precious" / "thesis.tex").write_text("keep me")
    from tinyplaces.preprocessing import store as store_module

    def decoded(*args, **kwargs):
        raise AssertionError("the frames were decoded before the folder was checked")

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(store_module, "tiny_images", decoded)
        with pytest.raises(ValueError, match="not a tiny-image store; not overwriting"):
            tinyfy(tmp_path / "photos", tmp_path / "precious")
    assert (tmp_path / "precious" / "thesis.tex").read_text() == "keep me"
    with pytest.raises(FileNotFoundError, match="No tiny-image store"):
        open_store(tmp_path / "precious")
    prov = json.loads((tmp_path / "s1" / "provenance.json").read_text())
    prov["format"] = "other"
    (tmp_path / "s1" / "provenance.json").write_text(json.dumps(prov))
    with pytest.raises(ValueError, match="is not a tinyplaces-tiny-store/1"):
        open_store(tmp_path / "s1")
    with pytest.raises(ValueError, match="one index row per image"):
        TinyStore(np.zeros((2, 24, 32), np.uint8), idx, {})


def test_dask_local_cluster_gives_the_same_store(tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    _small_cold(tmp_path / "cold", n=20)
    local = tinyfy(tmp_path / "cold", tmp_path / "local", n_jobs=1)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address=None) as cluster:
        dist = tinyfy(tmp_path / "cold", tmp_path / "dask", chunk_size=6,
                      scheduler=cluster.scheduler_address)
    assert np.array_equal(dist.images, local.images)
    assert dist.index == local.index
    assert dist.provenance["settings"]["scheduler"].startswith("inproc://")


def _flip_bytes(path, offset, n=64):
    data = bytearray(path.read_bytes())
    data[offset:offset + n] = bytes(b ^ 0xFF for b in data[offset:offset + n])
    path.write_bytes(bytes(data))  # same size


def test_damaged_store_is_named_and_rebuilt(tmp_path):
    _small_cold(tmp_path / "cold", n=12)
    good = tinyfy(tmp_path / "cold", tmp_path / "store", n_jobs=1)
    assert open_store(tmp_path / "store").provenance == good.provenance
    for name, offset in [("images.npy", 300), ("index.csv", 200)]:
        target = tmp_path / "store" / name
        _flip_bytes(target, offset)
        with pytest.raises(ValueError, match=rf"store at .*store is damaged: .*{name} does "
                                             r"not match the SHA-256 digest.*rebuild it"):
            open_store(tmp_path / "store")
        with pytest.warns(UserWarning, match=rf"rebuilding the tiny-image store at .*: .*"
                                             rf"{name} does not match") as rec:
            again = tinyfy(tmp_path / "cold", tmp_path / "store", n_jobs=1)
        assert len(rec) == 1 and "\n" not in str(rec[0].message)  # one line
        assert again.built and np.array_equal(again.images, good.images)
        assert again.index == good.index
        assert not tinyfy(tmp_path / "cold", tmp_path / "store").built  # sound again
    assert set(good.provenance["sha256"]) == {"images.npy", "index.csv",
                                              "index.csv.skipped.json"}
    # damage that the digests do not cover still says "damaged", never a traceback
    (tmp_path / "store" / "provenance.json").write_text("{not json")
    with pytest.raises(ValueError, match=r"damaged: provenance.json is not JSON"):
        open_store(tmp_path / "store")
    with pytest.warns(UserWarning, match="rebuilding"):
        assert tinyfy(tmp_path / "cold", tmp_path / "store").built
    (tmp_path / "store" / "images.npy").unlink()
    with pytest.raises(ValueError, match=r"damaged: images.npy is missing"):
        open_store(tmp_path / "store")


def test_store_without_digests_opens_and_is_rebuilt_once(tmp_path):
    # stores written before digests were recorded
    _small_cold(tmp_path / "cold", n=6)
    store = tinyfy(tmp_path / "cold", tmp_path / "store", n_jobs=1)
    prov_path = tmp_path / "store" / "provenance.json"
    prov = json.loads(prov_path.read_text())
    del prov["sha256"]
    prov_path.write_text(json.dumps(prov))
    assert np.array_equal(open_store(tmp_path / "store").images, store.images)
    assert tinyfy(tmp_path / "cold", tmp_path / "store").built  # to record the digests
    assert not tinyfy(tmp_path / "cold", tmp_path / "store").built


def test_two_tinyfy_into_one_folder_at_once(tmp_path):
    # two processes rebuilding one store again and again: their renames coincide
    _small_cold(tmp_path / "cold", n=8)
    (tmp_path / "errors").mkdir()
    (tmp_path / "out").mkdir()
    out = tmp_path / "out" / "store"
    ref = tinyfy(tmp_path / "cold", tmp_path / "ref", n_jobs=1)

    def work():
        warnings.simplefilter("ignore")
        deadline = time.monotonic() + 1.5
        while time.monotonic() < deadline:
            tinyfy(tmp_path / "cold", out, n_jobs=1, force=True)
        deadline = time.monotonic() + 1.5
        while time.monotonic() < deadline:  # the writes alone: more of them coincide
            ref.save(out)

    pids = [in_child(work, tmp_path / "errors") for _ in range(2)]
    codes = [exit_code(pid) for pid in pids]
    errors = [p.read_text() for p in (tmp_path / "errors").iterdir()]
    assert codes == [0, 0], errors[:1]
    assert litter(tmp_path / "out", "store") == []
    back = open_store(out)
    assert np.array_equal(back.images, ref.images) and back.index == ref.index


def _big_store(n=20000):
    return TinyStore(np.random.default_rng(0).integers(0, 256, (n, 24, 32), dtype=np.uint8),
                     FrameIndex({"label": ["CR"] * n}),
                     {"format": "tinyplaces-tiny-store/1"})


def test_ctrl_c_during_a_store_write_leaves_a_whole_store_and_no_litter(tmp_path):
    # a process writing a store again and again, interrupted at random moments
    store = _big_store(8000)
    (tmp_path / "errors").mkdir()
    (tmp_path / "out").mkdir()
    out = tmp_path / "out" / "store"
    rng = random.Random(0)
    codes = []
    ready = tmp_path / "ready"

    def work():
        ready.touch()
        while True:
            store.save(out)

    # a few seconds of interrupts, and at least 3 of them however loaded the machine
    # (each needs a fork and a first save; give up after 120 s)
    start = time.monotonic()
    while time.monotonic() - start < 4.0 or (len(codes) < 3
                                              and time.monotonic() - start < 120):
        ready.unlink(missing_ok=True)
        pid = in_child(work, tmp_path / "errors")
        while not ready.exists():
            time.sleep(0.001)
        time.sleep(rng.uniform(0, 0.15))
        os.kill(pid, signal.SIGINT)
        codes.append(exit_code(pid))
        assert litter(tmp_path / "out", "store") == []
        if out.exists():  # the old store or the new one, whole
            assert np.array_equal(open_store(out).images, store.images)
    errors = [p.read_text() for p in (tmp_path / "errors").iterdir()]
    assert set(codes) == {130}, errors[:1]
    assert len(codes) >= 3


def test_ctrl_c_just_before_the_swap_is_held_until_the_store_is_in_place(tmp_path):
    store = _big_store(100)
    (tmp_path / "out").mkdir()
    out = tmp_path / "out" / "store"
    for _ in range(2):  # the first write, then a replacement
        pid = in_child(signalled_before("rename", signal.SIGINT, lambda: store.save(out)), tmp_path)
        assert exit_code(pid) == 130
        assert litter(tmp_path / "out", "store") == []
        assert np.array_equal(open_store(out).images, store.images)


def _killed_after_the_exchange(store, out):
    """``store.save(out)`` killed just after its folder is exchanged with the old one."""
    from tinyplaces import _atomic

    def run():
        real = _atomic._exchange

        def exchange_then_die(a, b):
            done = real(a, b)
            os.kill(os.getpid(), signal.SIGKILL)
            return done

        _atomic._exchange = exchange_then_die
        store.save(out)
    return run


def test_a_writer_killed_just_after_the_swap_leaves_the_new_store(tmp_path):
    from tinyplaces import _atomic

    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir(), b.mkdir()
    (a / "1").touch()
    if not _atomic._exchange(a, b):
        pytest.skip("this file system cannot exchange two folders atomically")
    assert os.listdir(b) == ["1"] and os.listdir(a) == []
    old, new = _big_store(100), _big_store(120)
    (tmp_path / "out").mkdir()
    out = tmp_path / "out" / "store"
    old.save(out)
    pid = in_child(_killed_after_the_exchange(new, out), tmp_path)
    assert exit_code(pid) == -signal.SIGKILL
    assert np.array_equal(open_store(out).images, new.images)  # in place, whole
    (left,) = litter(tmp_path / "out", "store")  # the old store, under the temporary name
    assert left.startswith(".store.tmp-")
    assert np.array_equal(open_store(tmp_path / "out" / left).images, old.images)
    old.save(out)
    assert litter(tmp_path / "out", "store") == []


def test_without_the_exchange_a_store_a_killed_writer_moved_aside_is_put_back(tmp_path):
    # where the system cannot exchange names: the old store is renamed aside, then the
    # new one in; killed between the two, the next read (or write) puts the old one back
    from tinyplaces import _atomic

    old, new = _big_store(100), _big_store(120)
    (tmp_path / "out").mkdir()
    out = tmp_path / "out" / "store"
    old.save(out)

    def run():
        real, calls = os.rename, []

        def rename(*args):
            calls.append(args)
            if len(calls) == 3:  # tmp onto out (refused), out aside, then tmp onto out
                os.kill(os.getpid(), signal.SIGKILL)
            return real(*args)

        _atomic._exchange = lambda a, b: False
        os.rename = rename
        new.save(out)

    pid = in_child(run, tmp_path)
    assert exit_code(pid) == -signal.SIGKILL
    assert not out.exists()
    assert sorted(n.split("-")[0] for n in litter(tmp_path / "out")) == [".store.old",
                                                                          ".store.tmp"]
    assert np.array_equal(open_store(out).images, old.images)  # put back
    (left,) = litter(tmp_path / "out", "store")
    assert left.startswith(".store.tmp-")
    new.save(out)  # and the next write removes the rest
    assert litter(tmp_path / "out", "store") == []
    assert np.array_equal(open_store(out).images, new.images)
    # killed after its swap, before removing the old store: only that is left; a store
    # removed since by its owner is not brought back from it
    dead = _atomic.temporary_sibling(out, "old").name.replace(f"-{os.getpid()}-",
                                                              "-999999999-")
    shutil.copytree(out, tmp_path / "out" / dead)
    shutil.rmtree(out)
    with pytest.raises(FileNotFoundError, match="No tiny-image store"):
        open_store(out)
    assert litter(tmp_path / "out") == [dead]


def test_a_killed_writer_s_leftovers_are_removed_by_the_next_write(tmp_path):
    store = _big_store(100)
    (tmp_path / "out").mkdir()
    out = tmp_path / "out" / "store"
    store.save(out)
    pid = in_child(signalled_before("rename", signal.SIGKILL, lambda: store.save(out)), tmp_path)
    assert exit_code(pid) == -signal.SIGKILL
    assert np.array_equal(open_store(out).images, store.images)  # still whole
    (left,) = litter(tmp_path / "out", "store")  # SIGKILL runs no cleanup
    assert left.startswith(".store.tmp-")
    store.save(out)  # the next write removes it
    assert litter(tmp_path / "out", "store") == []
    # and random kills in the middle of writes leave the store whole
    rng = random.Random(1)
    for _ in range(5):
        pid = in_child(lambda: [store.save(out) for _ in range(1000)], tmp_path)
        time.sleep(rng.uniform(0.01, 0.1))
        os.kill(pid, signal.SIGKILL)
        assert exit_code(pid) == -signal.SIGKILL
        assert np.array_equal(open_store(out).images, store.images)
        store.save(out)
        assert litter(tmp_path / "out", "store") == []


def test_an_idol_tree_whose_robot_folders_are_links_is_read_as_idol(tmp_path):
    """Layout detection walked the tree without following links while the loaders
    followed them: an IDOL tree whose robot folders were links was read as an image
    folder whose rooms were the robots' names."""
    from tinyplaces.preprocessing.store import resolve_data

    for robot in ("minnie", "dumbo"):
        d = tmp_path / "real" / robot / "cloudy1"
        d.mkdir(parents=True)
        for t, room in ((1.5, "CR"), (2.5, "KT")):
            (d / f"t{t}_r{room}_x1_y2_a0.3.png").write_bytes(b"")
        (tmp_path / "idol").mkdir(exist_ok=True)
        (tmp_path / "idol" / robot).symlink_to(tmp_path / "real" / robot,
                                               target_is_directory=True)
    index, _, layout = resolve_data(tmp_path / "idol")
    assert layout == "idol"
    assert sorted(index["label"].tolist()) == ["CR", "CR", "KT", "KT"]
