import tarfile
import warnings

import numpy as np
import pytest
from cold_tree import (
    PLACES,
    gray_of,
    jpeg_bytes,
    names_of,
    real_lists,
    write_real,
    write_sequence,
    write_tar,
)

from tinyplaces.datasets import (
    FrameSkippedWarning,
    canonical_lab,
    load_cold,
    parse_frame_name,
    room_category,
)

needs_shared = pytest.mark.skipif(not PLACES.is_dir(),
                                  reason="../shared/data/cold-meta is absent")


def _labels(lst):
    return [line.rsplit(None, 1)[1] for line in lst.read_text().splitlines() if line.strip()]


def test_room_category_and_labs():
    assert room_category("2PO1-A") == "2PO"
    assert room_category("CR-B") == "CR"
    assert room_category("LAB") == "LAB"
    assert room_category(np.array(["2PO2-A", "PA"])).tolist() == ["2PO", "PA"]
    for name, lab in [("cold-freiburg", "freiburg"), ("Freiburg", "freiburg"),
                      ("Saarbrucken", "saarbruecken"), ("saarbruecken", "saarbruecken"),
                      ("COLD_Ljubljana", "ljubljana"), ("sim-freiburg", "sim-freiburg"),
                      ("sim-Saarbrucken", "sim-saarbruecken"), ("kitchen", None)]:
        assert canonical_lab(name) == lab


def test_frame_names_all_formats():
    f = parse_frame_name("t1152886489.631946_x0.200554_y0.000158_a0.000639.jpeg")
    assert (f["timestamp"], f["x"], f["y"], f["heading"]) == (
        1152886489.631946, 0.200554, 0.000158, 0.000639)
    g = parse_frame_name("t1151922584.426561_x0.762576_y-4.34677_a1.36297.jpeg")  # %g
    assert g["y"] == -4.34677
    assert parse_frame_name("t1.5_x1e-05_y-2e+03_a0.jpeg")["y"] == -2000.0  # %g exponent
    s = parse_frame_name("t1152212857.193444_x0.3068230_y-0.0158034_a-0.0096662.jpeg")
    assert s["heading"] == -0.0096662
    p = parse_frame_name("t1152886489.631946.jpeg")  # pose-less
    assert p["timestamp"] == 1152886489.631946 and np.isnan(p["x"])
    assert parse_frame_name("t1138915470.4_rPA_x6.2_y8.5_a-1.6.png")["room"] == "PA"
    assert parse_frame_name("image001.jpeg") is None


@needs_shared
@pytest.mark.parametrize("kind", ["dir", "tar"])
def test_real_freiburg_seq1(tmp_path, kind):
    write_real(tmp_path, "freiburg", "seq1_cloudy1", "cold-freiburg", kind=kind)
    lst = real_lists()[("freiburg", "seq1_cloudy1")]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        idx = load_cold(tmp_path)
    assert len(idx) == 1459 and idx.skipped == []
    assert idx.lengths().tolist() == [1459]
    names = names_of(lst)
    got = [m.rsplit("/", 1)[-1] if m else s.rsplit("/", 1)[-1]
           for s, m in idx.locations()]
    assert got == names  # places.lst order = time order
    assert idx["label"].tolist() == _labels(lst)
    assert np.all(np.diff(idx["timestamp"]) > 0)
    first = idx[0]
    assert first["lab"] == "freiburg" and first["sequence_id"] == "freiburg/seq1_cloudy1"
    assert (first["path"], first["part"], first["condition"], first["condition_index"]) == (
        1, "A", "cloudy", 1)
    assert (first["timestamp"], first["x"], first["y"], first["heading"]) == (
        1152886489.631946, 0.200554, 0.000158, 0.000639)
    assert set(idx["category"]) == {room_category(lb) for lb in _labels(lst)}
    if kind == "tar":
        assert first["member"] == f"seq1_cloudy1/std_cam/{names[0]}"
        assert first["source"].endswith("seq1_cloudy1.tar")
    else:
        assert first["member"] == "" and first["source"].endswith(names[0])


@needs_shared
def test_all_nine_real_lists_mixed_layouts(tmp_path):
    folders = {"freiburg": "Freiburg", "ljubljana": "cold-ljubljana",
               "saarbruecken": "Saarbrucken"}
    for i, (lab, seq) in enumerate(real_lists()):
        write_real(tmp_path / "COLD", lab, seq, folders[lab], kind="tar" if i % 2 else "dir")
    idx = load_cold(tmp_path / "COLD")
    assert len(idx) == 16261 and not idx.skipped
    assert idx.sequence_ids().tolist() == [f"{lab}/{seq}" for lab, seq in real_lists()]
    lj = idx.where(lab="ljubljana")
    assert set(lj["part"]) == {"A"}  # no suffix in Ljubljana: part from the path
    assert set(lj["label"]) >= {"PA", "CR"} and set(lj["category"]) >= {"PA", "CR"}
    assert set(idx.where(path=3)["part"]) == {"B"}
    # filters
    assert len(load_cold(tmp_path / "COLD", labs="Saarbrucken", sequences=[1, 2])) == 997 + 2815
    assert len(load_cold(tmp_path / "COLD", parts="B")) == 2236 + 858 + 1371
    assert len(load_cold(tmp_path / "COLD", conditions="cloudy1", labs=["freiburg"])) == (
        1459 + 2146 + 2236)
    assert len(load_cold(tmp_path / "COLD" / "Freiburg" / "seq1_cloudy1")) == 1459
    assert len(load_cold(tmp_path / "COLD" / "Freiburg" / "seq2_cloudy1.tar")) == 2146
    assert len(load_cold(tmp_path / "COLD" / "Saarbrucken")) == 997 + 2815 + 858 + 1371
    with pytest.raises(ValueError, match="matches"):
        load_cold(tmp_path / "COLD", conditions="night")
    with pytest.raises(ValueError, match="unknown lab"):
        load_cold(tmp_path / "COLD", labs="paris")


def test_sim_labs_keep_their_name(tmp_path):
    names = ["t1.000000_x0.1_y0.2_a0.3.jpeg", "t1.200000.jpeg"]
    write_sequence(tmp_path / "sim-freiburg", "seq3_night2",
                   f"{names[0]} CR-B\n{names[1]} 2PO1-B\n", names)
    idx = load_cold(tmp_path)
    assert idx["lab"].tolist() == ["sim-freiburg"] * 2
    assert idx[0]["sequence_id"] == "sim-freiburg/seq3_night2"
    assert (idx[1]["condition"], idx[1]["condition_index"], idx[1]["path"]) == ("night", 2, 3)
    assert np.isnan(idx[1]["x"]) and idx[1]["timestamp"] == 1.2


def _bad_sequence(tmp_path, kind):
    names = [f"t{i}.000000_x0.0_y0.0_a0.0.jpeg" for i in range(1, 7)]
    lst = (f"{names[0]} CR-A\n"
           f"{names[1]}\n"                # malformed: no label
           f"{names[2]} CR-A\n"           # missing image
           f"{names[3]} KT-A\n"
           f"{names[3]} PA-A\n"           # listed twice
           f"{names[4]} C?R\n")           # unreadable label
    frames = {n: b"jpeg" for n in names if n != names[2]}  # names[5] is not in places.lst
    frames["t9.jpeg"] = b"unlisted"
    return write_sequence(tmp_path / "freiburg", "seq1_cloudy1", lst, names, kind=kind,
                          frames=frames), names


@pytest.mark.parametrize("kind", ["dir", "tar"])
def test_bad_inputs_are_skipped_and_recorded(tmp_path, kind):
    _, names = _bad_sequence(tmp_path, kind)
    with pytest.warns(FrameSkippedWarning) as rec:
        idx = load_cold(tmp_path)
    assert idx["label"].tolist() == ["CR-A", "KT-A"]
    reasons = " | ".join(r["reason"] for r in idx.skipped)
    assert "line 2 has no room label" in reasons
    assert "named in places.lst line 3 but missing" in reasons
    assert f"lists {names[3]} a second time" in reasons
    assert "unreadable room label 'C?R'" in reasons
    assert "not in places.lst" in reasons
    skipped_files = {(r["member"] or r["source"]).rsplit("/", 1)[-1] for r in idx.skipped}
    assert names[5] in skipped_files and "t9.jpeg" in skipped_files and names[2] in skipped_files
    # every image that is present is either in the index or in the record
    assert len(idx) + sum("not in places.lst" in r["reason"] for r in idx.skipped) == 6
    assert any(names[2] in str(w.message) for w in rec)


def test_truncated_tar(tmp_path):
    names = [f"t{i}.000000_x0.0_y0.0_a0.0.jpeg" for i in range(1, 5)]
    lst = "".join(f"{n} CR-A\n" for n in names)
    # places.lst first, then the frames; cut the file in the middle of the last frame
    path = tmp_path / "freiburg" / "seq1_cloudy1.tar"
    path.parent.mkdir()
    import io
    with tarfile.open(path, "w") as tf:
        for name, data in [("seq1_cloudy1/localization/places.lst", lst.encode())] + [
                (f"seq1_cloudy1/std_cam/{n}", bytes(3000)) for n in names]:
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tf.addfile(info, io.BytesIO(data))
    blob = path.read_bytes()
    path.write_bytes(blob[:512 * 3 + 3 * (512 + 3072) + 512 + 1000])
    with pytest.warns(FrameSkippedWarning, match="cut off"):
        idx = load_cold(tmp_path)
    assert len(idx) == 3
    assert [r["reason"] for r in idx.skipped] == ["cut off in the tar"]
    assert idx.skipped[0]["member"].endswith(names[3])


def test_sequence_without_places_lst(tmp_path):
    d = tmp_path / "ljubljana" / "seq2_sunny1" / "std_cam"
    d.mkdir(parents=True)
    (d / "t1.jpeg").write_bytes(b"x")
    with pytest.warns(FrameSkippedWarning, match="no localization/places.lst"):
        with pytest.raises(ValueError, match="no labelled frame"):
            load_cold(tmp_path)


def test_empty_or_unrecognised_folder(tmp_path):
    with pytest.raises(ValueError, match=r"No COLD sequences found .*seqN_<condition><k>"):
        load_cold(tmp_path)
    (tmp_path / "elsewhere" / "seq1_cloudy1" / "std_cam").mkdir(parents=True)
    with pytest.raises(ValueError, match="Cannot tell which COLD lab"):
        load_cold(tmp_path)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_cold(tmp_path / "nope")


def test_a_cold_tree_with_a_mistake_is_not_read_as_an_image_folder(tmp_path):
    """load_data (what train and evaluate read) falls back to an image folder only where
    there is no COLD sequence at all: the runs of a lab folder it cannot name were read
    as two "rooms" before, and trained on."""
    from tinyplaces.datasets import load_data

    names = [f"t{i}.000000_x0.0_y0.0_a0.0.jpeg" for i in range(1, 4)]
    for seq in ("seq1_cloudy1", "seq1_night1"):
        write_sequence(tmp_path / "unnamed" / "runs-of-my-lab", seq,
                       "".join(f"{n} CR-A\n" for n in names), names)
    with pytest.raises(ValueError, match="Cannot tell which COLD lab"):
        load_data(tmp_path / "unnamed" / "runs-of-my-lab")
    folder = tmp_path / "photos"                # no sequence: an image folder, as before
    for room in ("kitchen", "office"):
        (folder / room).mkdir(parents=True)
        (folder / room / "a.jpg").write_bytes(jpeg_bytes(gray_of(1)))
    index, kind = load_data(folder)
    assert kind == "folder" and sorted(set(index["label"])) == ["kitchen", "office"]


def _cold_tar(path, names, lst_first=True, links=(), listed=None):
    """A sequence tar: places.lst (first or last) naming ``listed`` (default ``names``),
    one 3000-byte frame per name, and ``links`` (name, ("hard"|"sym", target)) in
    std_cam. Returns the header offsets."""
    seq = path.stem
    lst = "".join(f"{n} CR-A\n" for n in (names if listed is None else listed)).encode()
    members = [(f"{seq}/std_cam/{n}", bytes(3000)) for n in names]
    members += [(f"{seq}/std_cam/{n}", link) for n, link in links]
    lst_member = (f"{seq}/localization/places.lst", lst)
    members = [lst_member, *members] if lst_first else [*members, lst_member]
    return write_tar(path, members)


def test_tar_cut_at_a_member_boundary(tmp_path):
    names = [f"t{i}.000000_x0.0_y0.0_a0.0.jpeg" for i in range(1, 7)]
    # places.lst first: it names the frames the cut tar lacks
    path = tmp_path / "freiburg" / "seq1_cloudy1.tar"
    offsets = _cold_tar(path, names)
    path.write_bytes(path.read_bytes()[:offsets[4]])  # keeps places.lst and 3 frames
    with pytest.warns(FrameSkippedWarning, match="ends early"):
        idx = load_cold(tmp_path)
    assert len(idx) == 3
    missing = [r for r in idx.skipped if "missing" in r["reason"]]
    assert [r["member"] for r in missing] == [f"seq1_cloudy1/std_cam/{n}" for n in names[3:]]
    assert all("the tar ends early" in r["reason"] for r in missing)
    # places.lst last: cut off with the frames, so no label, and the tar's end is recorded
    path.unlink()
    offsets = _cold_tar(path, names, lst_first=False)
    path.write_bytes(path.read_bytes()[:offsets[4] + 100])  # inside a header
    with pytest.warns(FrameSkippedWarning) as rec:
        with pytest.raises(ValueError, match="no labelled frame"):
            load_cold(tmp_path)
    assert any("ends early" in str(w.message) for w in rec)
    from tinyplaces.datasets.cold import _load_sequence

    records = _load_sequence("freiburg", "seq1_cloudy1", "tar", path).skipped
    assert sum("the tar ends early" in r["reason"] for r in records) == 1
    assert sum("no label" in r["reason"] for r in records) == 4


def test_a_tar_cut_inside_its_first_header_is_a_record_not_the_end_of_the_others(tmp_path):
    """A sequence tar cut inside its first header stopped load_cold for every sequence
    (one cut later gave skipped frames); it is now a record of its own, and the error
    only when no tar can be read."""
    names = [f"t{i}.000000_x0.0_y0.0_a0.0.jpeg" for i in range(1, 4)]
    good = tmp_path / "freiburg" / "seq1_cloudy1.tar"
    cut = tmp_path / "freiburg" / "seq2_night1.tar"
    _cold_tar(good, names)
    _cold_tar(cut, names)
    cut.write_bytes(cut.read_bytes()[:300])
    with pytest.warns(FrameSkippedWarning, match=r"seq2_night1\.tar: .*not a readable "
                                                 "uncompressed tar file.*: the sequence "
                                                 "seq2_night1 is not read"):
        idx = load_cold(tmp_path)
    assert len(idx) == 3 and set(idx["sequence"]) == {"seq1_cloudy1"}
    assert [r["source"] for r in idx.skipped] == [str(cut)]
    with pytest.raises(ValueError, match="not a readable uncompressed tar file"):
        load_cold(cut)                    # the only one: the error, as it was
    from tinyplaces.datasets.inputs import load_data

    with pytest.raises(ValueError, match="not a readable uncompressed tar file"):
        load_data(cut)                    # as train DATA: not "is not a data set"
    # beside a dangling link, nothing readable: the tar's own error, not "no frame"
    good.unlink()
    (tmp_path / "freiburg" / "seq3_sunny1").symlink_to(tmp_path / "unmounted")
    with pytest.raises(ValueError, match="not a readable uncompressed tar file") as caught:
        load_cold(tmp_path)
    assert "hold no labelled frame" not in str(caught.value)


def test_a_readable_copy_of_a_sequence_wins_over_an_unreadable_tar_of_it(tmp_path):
    # the cut tar came first in the walk: the good folder was dropped as its duplicate
    names = [f"t{i}.000000_x0.0_y0.0_a0.0.jpeg" for i in range(1, 4)]
    cut = tmp_path / "cold-freiburg" / "seq1_cloudy1.tar"
    _cold_tar(cut, names)
    cut.write_bytes(cut.read_bytes()[:300])
    write_sequence(tmp_path / "freiburg", "seq1_cloudy1",
                   "".join(f"{n} CR-A\n" for n in names), names)
    with pytest.warns(FrameSkippedWarning, match=r"seq1_cloudy1\.tar: duplicate of .*"
                                                 r"freiburg/seq1_cloudy1 "):
        idx = load_cold(tmp_path)
    assert len(idx) == 3 and all("freiburg/seq1_cloudy1/" in s for s in idx["source"])


def test_links_in_sequences_are_recorded(tmp_path):
    names = [f"t{i}.000000_x0.0_y0.0_a0.0.jpeg" for i in range(1, 4)]
    extra = "t9.000000_x0.0_y0.0_a0.0.jpeg"
    path = tmp_path / "freiburg" / "seq1_cloudy1.tar"
    # places.lst names names[0] (a file) and names[1] (a hard link); extra is unlisted
    _cold_tar(path, names[:1], links=[(names[1], ("hard", f"seq1_cloudy1/std_cam/{names[0]}")),
                                      (extra, ("sym", names[0]))], listed=names[:2])
    with pytest.warns(FrameSkippedWarning, match="link"):
        idx = load_cold(tmp_path)
    assert len(idx) == 1
    reasons = {r["member"].rsplit("/", 1)[1]: r["reason"] for r in idx.skipped}
    assert reasons[names[1]] == (f"a hard link to seq1_cloudy1/std_cam/{names[0]} in the "
                                 "tar: links are not followed")
    assert reasons[extra].startswith(f"a symbolic link to {names[0]} in the tar")
    # a folder sequence: a frame, and a whole sequence, linked to nothing
    path.unlink()
    seq = write_sequence(tmp_path / "freiburg", "seq1_cloudy1",
                         "".join(f"{n} CR-A\n" for n in names), names[:2])
    (seq / "std_cam" / names[2]).symlink_to(tmp_path / "gone.jpeg")
    (tmp_path / "freiburg" / "seq2_night1").symlink_to(tmp_path / "unmounted")
    with pytest.warns(FrameSkippedWarning, match="symbolic link"):
        idx = load_cold(tmp_path)
    assert len(idx) == 2
    reasons = [r["reason"] for r in idx.skipped]
    assert any(r.startswith("a symbolic link to") and "gone.jpeg, which does not exist" in r
               for r in reasons)
    assert any("unmounted, which does not exist: the sequence seq2_night1 is not read" in r
               for r in reasons)
