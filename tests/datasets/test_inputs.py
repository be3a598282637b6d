"""load_inputs (what predict reads): tars that end early, links, links to nothing."""

import warnings

import pytest
from cold_tree import gray_of, jpeg_bytes, write_tar

from tinyplaces.datasets import FrameSkippedWarning, load_inputs
from tinyplaces.preprocessing import TinyImages

NAMES = [f"t{i}.000000_x0.0_y0.0_a0.0.jpeg" for i in range(1, 7)]


def _sequence_tar(path, with_list=True, links=()):
    """seq1_cloudy1/localization/places.lst (first), then the frames of NAMES, then
    ``links``; returns the header offsets."""
    members = ([("seq1_cloudy1/localization/places.lst",
                 "".join(f"{n} CR-A\n" for n in NAMES).encode())] if with_list else [])
    members += [(f"seq1_cloudy1/std_cam/{n}", jpeg_bytes(gray_of(i)))
                for i, n in enumerate(NAMES)]
    members += list(links)
    return write_tar(path, members)


def _skipped_frames(index):
    t = TinyImages(on_error="skip")
    with pytest.warns(FrameSkippedWarning):
        t.transform(index)
    return {index["member"][r["position"]].rsplit("/", 1)[1]: r["reason"]
            for r in t.skipped_}


def test_a_cut_tar_with_places_lst_gives_its_missing_frames_as_skipped(tmp_path):
    path = tmp_path / "seq1_cloudy1.tar"
    offsets = _sequence_tar(path)
    whole = path.read_bytes()
    for cut in (offsets[4], offsets[4] + 100):  # at a member boundary, inside a header
        path.write_bytes(whole[:cut])
        with pytest.warns(FrameSkippedWarning, match=r"ends early .*; 3 frames that its "
                                                     "places.lst names are missing"):
            index = load_inputs([str(path)])
        # all six frames, in time order, one run: the three the tar lacks in their place
        assert [m.rsplit("/", 1)[1] for m in index["member"]] == NAMES
        assert index.lengths().tolist() == [6]
        reasons = _skipped_frames(index)
        assert sorted(reasons) == NAMES[3:]
        assert all("ends early" in r for r in reasons.values())


def test_a_cut_tar_without_a_listing_warns_that_it_ends_early(tmp_path):
    path = tmp_path / "plain.tar"
    offsets = _sequence_tar(path, with_list=False)
    path.write_bytes(path.read_bytes()[:offsets[3]])
    with pytest.warns(FrameSkippedWarning, match=r"plain.tar: the tar ends early \(the two "
                                                 r"zero blocks .* missing after 3 members"
                                                 r".*\); frames after that are missing"):
        index = load_inputs([str(path)])
    assert len(index) == 3 and "ends early" in index.skipped[0]["reason"]
    whole = tmp_path / "whole.tar"
    _sequence_tar(whole, with_list=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert len(load_inputs([str(whole)])) == 6  # a whole tar: not a word


def test_links_in_a_tar_and_links_to_nothing_are_skipped_frames(tmp_path):
    path = tmp_path / "links.tar"
    _sequence_tar(path, with_list=False, links=[
        ("seq1_cloudy1/std_cam/t7.000000.jpeg", ("hard", f"seq1_cloudy1/std_cam/{NAMES[0]}")),
        ("seq1_cloudy1/std_cam/t8.000000.jpeg", ("sym", NAMES[1]))])
    index = load_inputs([str(path)])
    assert len(index) == 8
    reasons = _skipped_frames(index)
    assert reasons["t7.000000.jpeg"].endswith(f"is a hard link to seq1_cloudy1/std_cam/"
                                              f"{NAMES[0]}: links in a tar are not followed")
    assert "a symbolic link to" in reasons["t8.000000.jpeg"]
    folder = tmp_path / "frames"
    folder.mkdir()
    (folder / "a.jpeg").write_bytes(jpeg_bytes(40))
    (folder / "b.jpeg").symlink_to(tmp_path / "gone.jpeg")
    (folder / "c.tar").symlink_to(tmp_path / "gone.tar")
    with pytest.warns(FrameSkippedWarning, match=r"c.tar: a symbolic link to .*gone.tar"):
        index = load_inputs([str(folder)])
    assert [s.rsplit("/", 1)[1] for s in index["source"]] == ["a.jpeg", "b.jpeg"]
    t = TinyImages(on_error="skip")
    with pytest.warns(FrameSkippedWarning, match=r"b.jpeg is a symbolic link to .*gone.jpeg, "
                                                 "which does not exist"):
        assert t.transform(index).shape == (1, 768)
    with pytest.raises(FileNotFoundError, match=r"b.jpeg: it is a symbolic link to"):
        load_inputs([str(folder / "b.jpeg")])



def test_a_folder_s_links_to_folders_are_followed_once(tmp_path):
    # predict FOLDER answered only the images beside a link to a folder of frames
    cam = tmp_path / "elsewhere" / "cam"
    cam.mkdir(parents=True)
    for i in range(4):
        (cam / f"{i}.jpeg").write_bytes(jpeg_bytes(40 + i))
    folder = tmp_path / "frames"
    folder.mkdir()
    (folder / "a.jpeg").write_bytes(jpeg_bytes(40))
    (folder / "cam").symlink_to(cam, target_is_directory=True)
    (cam / "loop").symlink_to(folder, target_is_directory=True)
    with pytest.warns(UserWarning, match="cam/loop is the folder .* again") as caught:
        index = load_inputs([str(folder)])
    assert sum("not read twice" in str(w.message) for w in caught) == 1  # not per walk
    assert sorted(s.split("/frames/", 1)[1] for s in index["source"]) == [
        "a.jpeg", "cam/0.jpeg", "cam/1.jpeg", "cam/2.jpeg", "cam/3.jpeg"]
    assert index.skipped == []


def test_a_folder_s_unreadable_tars_are_recorded_and_tool_litter_left_out(tmp_path):
    """predict FOLDER: a .tar that is empty or cut inside its first header was dropped
    without a word (its frames missing from the answers); it is now a warning and a
    record. Hidden folders and files (.ipynb_checkpoints/, macOS's ._ copies) and
    __MACOSX/ are no frames; GIF and the other JPEG endings are read."""
    good = tmp_path / "seq1_cloudy1.tar"
    _sequence_tar(good)
    (tmp_path / "seq1_night1.tar").write_bytes(b"")
    (tmp_path / "seq1_sunny1.tar").write_bytes(good.read_bytes()[:300])
    for folder in (".ipynb_checkpoints", "__MACOSX"):
        (tmp_path / folder).mkdir()
        (tmp_path / folder / "a.jpeg").write_bytes(jpeg_bytes(gray_of(1)))
    (tmp_path / "._b.jpeg").write_bytes(b"\0\5\26\7")
    (tmp_path / "c.jfif").write_bytes(jpeg_bytes(gray_of(2)))
    (tmp_path / "d.jpe").write_bytes(jpeg_bytes(gray_of(3)))
    with pytest.warns(FrameSkippedWarning, match="not a readable tar") as caught:
        index = load_inputs([str(tmp_path)])
    bad = sorted(r["source"].rsplit("/", 1)[1] for r in index.skipped)
    assert bad == ["seq1_night1.tar", "seq1_sunny1.tar"] and len(caught) == 2
    names = sorted(s.rsplit("/", 1)[1] for s in index["source"] if not s.endswith(".tar"))
    assert names == ["c.jfif", "d.jpe"]
    assert (index["source"] == str(good)).sum() == len(NAMES)


def test_a_tar_given_by_name_that_cannot_be_read_says_so(tmp_path):
    path = tmp_path / "seq1_cloudy1.tar"
    path.write_bytes(b"")
    with pytest.raises(ValueError, match="seq1_cloudy1.tar is not a readable tar"):
        load_inputs([str(path)])


def test_macos_litter_inside_a_tar_is_no_frame(tmp_path):
    path = tmp_path / "run.tar"
    write_tar(path, [("run/0.jpeg", jpeg_bytes(gray_of(1))), ("run/._0.jpeg", b"\0\5\26"),
                     ("__MACOSX/run/._0.jpeg", b"\0\5\26")])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        index = load_inputs([str(path)])
    assert index["member"].tolist() == ["run/0.jpeg"]
