import numpy as np
import pytest
from cold_tree import SHARED, jpeg_bytes

from tinyplaces.datasets import (
    FrameSkippedWarning,
    load_idol,
    load_image_folder,
    load_manifest,
)
from tinyplaces.exceptions import InputError

ROOMS = SHARED / "places365-rooms"


def test_idol_room_in_name(tmp_path):
    d = tmp_path / "IDOL2" / "minnie" / "night3"
    d.mkdir(parents=True)
    for name in ["t1138915470.623443_rPA_x6.19176_y8.48056_a-1.67624.png",
                 "t1138915470.423443_rCR_x6.20243_y8.58076_a-1.67569.png",
                 "t1138915471.0_x1_y2_a3.png"]:
        (d / name).write_bytes(b"")
    (tmp_path / "IDOL2" / "dumbo" / "cloudy1").mkdir(parents=True)
    (tmp_path / "IDOL2" / "dumbo" / "cloudy1" / "t5.0_rKT_x0_y0_a0.png").write_bytes(b"")
    with pytest.warns(FrameSkippedWarning, match="no room in the file name"):
        idx = load_idol(tmp_path / "IDOL2")
    assert idx["label"].tolist() == ["KT", "CR", "PA"]  # dumbo first; time order in minnie
    assert idx["lab"].tolist() == ["dumbo", "minnie", "minnie"]
    assert idx.lengths().tolist() == [1, 2]
    r = idx[1]
    assert (r["condition"], r["condition_index"], r["sequence"], r["sequence_id"]) == (
        "night", 3, "night3", "minnie/night3")
    assert (r["x"], r["y"], r["heading"]) == (6.20243, 8.58076, -1.67569)
    assert len(idx.skipped) == 1
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="No KTH-IDOL2 frames"):
        load_idol(tmp_path / "empty")


def test_image_folder_sorted_and_deterministic(tmp_path):
    for cls, files in {"kitchen": ["b.jpg", "a.JPG", "sub/c.png"], "bathroom": ["z.jpg"],
                       "empty": []}.items():
        (tmp_path / cls / "sub").mkdir(parents=True)
        for f in files:
            (tmp_path / cls / f).write_bytes(jpeg_bytes(100))
    (tmp_path / "kitchen" / "notes.txt").write_text("not an image")
    (tmp_path / "stray.jpg").write_bytes(b"")
    with pytest.warns(FrameSkippedWarning, match="not inside a class folder"):
        idx = load_image_folder(tmp_path)
    assert idx["label"].tolist() == ["bathroom", "kitchen", "kitchen", "kitchen"]
    assert [s.rsplit("/", 1)[1] for s in idx["source"]] == ["z.jpg", "a.JPG", "b.jpg", "c.png"]
    assert idx.lengths().tolist() == [1, 1, 1, 1]  # photos: no time order
    assert idx["category"].tolist() == idx["label"].tolist()
    with pytest.raises(ValueError, match="No images found in class folders"):
        load_image_folder(tmp_path / "empty")
    with pytest.raises(InputError, match="is a file"):
        load_image_folder(tmp_path / "stray.jpg")


@pytest.mark.skipif(not ROOMS.is_dir(), reason="../shared/data/places365-rooms is absent")
def test_real_places365_eval_folder():
    idx = load_image_folder(ROOMS / "eval")
    assert len(idx) == 600
    labels, counts = np.unique(idx["label"], return_counts=True)
    assert labels.tolist() == ["bathroom", "bedroom", "dining_room", "entrance_hall",
                               "kitchen", "living_room"]
    assert counts.tolist() == [100] * 6


def test_manifest(tmp_path):
    (tmp_path / "img").mkdir()
    for n in ["a", "b", "c", "d"]:
        (tmp_path / "img" / f"{n}.jpg").write_bytes(b"")
    (tmp_path / "m.csv").write_text(
        "path,label,sequence,timestamp,lab,extra\n"
        "img/b.jpg,CR-A,run1,2.5,freiburg,x\n"
        "img/a.jpg,2PO1-A,run1,1.0,freiburg,x\n"
        "img/c.jpg,KT,run2,0.5,,x\n"
        "img/missing.jpg,KT,run2,0.7,,x\n"
        "img/d.jpg,,run2,0.9,,x\n"
        "img/d.jpg,PA,run2,soon,,x\n")
    with pytest.warns(FrameSkippedWarning):
        idx = load_manifest(tmp_path / "m.csv")
    assert idx["label"].tolist() == ["2PO1-A", "CR-A", "KT"]
    assert idx["category"].tolist() == ["2PO", "CR", "KT"]
    assert idx["sequence_id"].tolist() == ["freiburg/run1", "freiburg/run1", "run2"]
    assert idx["timestamp"].tolist() == [1.0, 2.5, 0.5]
    reasons = [r["reason"] for r in idx.skipped]
    assert [r["line"] for r in idx.skipped] == [5, 6, 7]
    assert "missing file" in reasons[0] and "empty label" in reasons[1]
    assert "could not convert" in reasons[2]
    (tmp_path / "bad.csv").write_text("file,room\nimg/a.jpg,CR\n")
    with pytest.raises(ValueError, match=r"lacks the column\(s\) \['path', 'label'\]"):
        load_manifest(tmp_path / "bad.csv")
    (tmp_path / "plain.csv").write_text("path,label\nimg/a.jpg,CR\nimg/b.jpg,CR\n")
    assert load_manifest(tmp_path / "plain.csv").lengths().tolist() == [1, 1]


def test_manifest_labels_are_rooms_unless_they_are_cold_labels(tmp_path):
    """COLD's rule (the -A/-B part and trailing digits dropped) folds COLD's own labels
    into its rooms; a user's labels are the rooms as written: office1 and office2, Room
    101 and Room 102 (no room "Room " with a trailing space), R1 and R2 stay apart,
    quietly, with or without a category column."""
    import warnings

    (tmp_path / "img").mkdir()
    names = "abcdefghij"
    for n in names:
        (tmp_path / "img" / f"{n}.jpg").write_bytes(b"")
    labels = ["kitchen", "office1", "office2", "Room 101", "Room 102", "R1", "R2",
              "hall-b", "Lab2", "kitchen"]
    (tmp_path / "m.csv").write_text("path,label\n" + "".join(
        f"img/{n}.jpg,{label}\n" for n, label in zip(names, labels, strict=True)))
    (tmp_path / "empty.csv").write_text("path,label,category\n" + "".join(
        f"img/{n}.jpg,{label},\n" for n, label in zip(names, labels, strict=True)))
    (tmp_path / "cold.csv").write_text("path,label\nimg/a.jpg,2PO1-A\nimg/b.jpg,2PO2-A\n"
                                       "img/c.jpg,CR-B\nimg/d.jpg,1PO1\nimg/e.jpg,LAB\n")
    (tmp_path / "named.csv").write_text("path,label,category\nimg/a.jpg,office1,office\n"
                                        "img/b.jpg,office2,office\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for name in ("m.csv", "empty.csv"):
            idx = load_manifest(tmp_path / name)
            assert idx["category"].tolist() == labels
        assert load_manifest(tmp_path / "cold.csv")["category"].tolist() == [
            "2PO", "2PO", "CR", "1PO", "LAB"]
        assert set(load_manifest(tmp_path / "named.csv")["category"]) == {"office"}


def test_label_category_folds_only_cold_labels_of_cold_rooms():
    from tinyplaces.datasets._names import label_category

    assert label_category(" 2PO1-A ") == "2PO"
    assert label_category("CR-B") == "CR"
    assert label_category("R1") == "R1"            # COLD-like, but R is no COLD room
    assert label_category("cr1") == "cr1"          # not COLD's upper case
    assert label_category(np.array(["KT2", "Room 7"])).tolist() == ["KT", "Room 7"]


def test_an_image_folder_of_split_folders_is_refused_not_read_as_rooms(tmp_path):
    """root/train/<room>/ beside root/test/<room>/: its "rooms" would be train and test
    (a model of two rooms named after the splits); train and evaluate take the splits
    themselves, eval/, test/ or val/ beside train/."""
    from tinyplaces.datasets.folders import split_folders

    for split in ("train", "test"):
        for room in ("kitchen", "office"):
            (tmp_path / split / room).mkdir(parents=True)
            (tmp_path / split / room / "1.jpg").write_bytes(b"")
    with pytest.raises(ValueError, match="split folders test, train.*give one split"):
        load_image_folder(tmp_path)
    assert load_image_folder(tmp_path / "train")["label"].tolist() == ["kitchen", "office"]
    assert split_folders(tmp_path) == (tmp_path / "train", tmp_path / "test")
    from tinyplaces.tasks import _split  # what train and evaluate read

    assert (_split(tmp_path, 0), _split(tmp_path, 1)) == (
        tmp_path / "train", tmp_path / "test")
    (tmp_path / "eval").mkdir()
    assert split_folders(tmp_path) == (tmp_path / "train", tmp_path / "eval")
    assert split_folders(tmp_path / "train") is None


def test_manifest_listing_a_frame_twice(tmp_path):
    (tmp_path / "img").mkdir()
    for n in ["a", "b"]:
        (tmp_path / "img" / f"{n}.jpg").write_bytes(b"")
    (tmp_path / "m.csv").write_text("path,label\n"
                                    "img/a.jpg,KT\n"
                                    "img/b.jpg,CR\n"
                                    "img/a.jpg,KT\n"       # the same frame again
                                    "./img/../img/b.jpg,CR\n")  # the same file, spelt otherwise
    with pytest.warns(FrameSkippedWarning) as rec:
        idx = load_manifest(tmp_path / "m.csv")
    assert idx["label"].tolist() == ["KT", "CR"]  # each frame once: evaluate counts it once
    messages = [str(w.message) for w in rec]
    assert "manifest line 4 lists img/a.jpg again (first on line 2); the first kept" in \
        messages[0]
    assert "manifest line 5 lists ./img/../img/b.jpg again (first on line 3)" in messages[1]
    assert [r["line"] for r in idx.skipped] == [4, 5]
    # the same frame under two labels: which one is right is not ours to guess
    (tmp_path / "two.csv").write_text("path,label\nimg/a.jpg,KT\nimg/b.jpg,CR\n"
                                      "img/a.jpg,CR\n")
    with pytest.raises(InputError, match=r"two.csv gives img/a.jpg two labels: 'KT' on line "
                                         r"2 and 'CR' on line 4"):
        load_manifest(tmp_path / "two.csv")
    # a tar member is a frame of its own: the same tar with two members is no duplicate
    (tmp_path / "t.csv").write_text("path,label,member\nimg/a.jpg,KT,x/1.jpg\n"
                                    "img/a.jpg,CR,x/2.jpg\n")
    assert len(load_manifest(tmp_path / "t.csv")) == 2


def test_links_to_nothing_are_skipped_and_recorded(tmp_path):
    (tmp_path / "photos" / "kitchen").mkdir(parents=True)
    (tmp_path / "photos" / "kitchen" / "1.jpg").write_bytes(jpeg_bytes(50))
    (tmp_path / "photos" / "kitchen" / "2.jpg").symlink_to(tmp_path / "gone.jpg")
    with pytest.warns(FrameSkippedWarning, match=r"2.jpg: a symbolic link to .*gone.jpg, "
                                                 "which does not exist"):
        idx = load_image_folder(tmp_path / "photos")
    assert len(idx) == 1 and len(idx.skipped) == 1
    assert idx.skipped[0]["source"].endswith("kitchen/2.jpg")
    idol = tmp_path / "idol" / "minnie" / "cloudy1"
    idol.mkdir(parents=True)
    (idol / "t1.5_rCR_x1_y2_a0.3.png").write_bytes(b"")
    (idol / "t2.5_rKT_x1_y2_a0.3.png").symlink_to(tmp_path / "gone.png")
    with pytest.warns(FrameSkippedWarning, match="a symbolic link to"):
        idx = load_idol(tmp_path / "idol")
    assert idx["label"].tolist() == ["CR"] and "symbolic link" in idx.skipped[0]["reason"]
    (tmp_path / "m.csv").write_text("path,label\nphotos/kitchen/1.jpg,KT\n"
                                    "photos/kitchen/2.jpg,KT\n")
    with pytest.warns(FrameSkippedWarning, match=r"manifest line 3 names a symbolic link"):
        assert len(load_manifest(tmp_path / "m.csv")) == 1


def test_a_room_that_is_a_link_to_a_folder_is_read_and_a_loop_is_not_followed(tmp_path):
    """A room folder that is a link to where its images lie was left out without a word
    (os.walk does not follow links); it is followed now, and a link back to a folder
    it lies in (a loop) is not."""
    elsewhere = tmp_path / "disk" / "corridor-frames"
    elsewhere.mkdir(parents=True)
    for i in range(3):
        (elsewhere / f"{i}.jpg").write_bytes(b"")
    root = tmp_path / "photos"
    (root / "kitchen").mkdir(parents=True)
    (root / "kitchen" / "1.jpg").write_bytes(b"")
    (root / "corridor").symlink_to(elsewhere, target_is_directory=True)
    (root / "kitchen" / "again").symlink_to(root, target_is_directory=True)   # a loop
    (elsewhere / "up").symlink_to(tmp_path / "disk", target_is_directory=True)  # one more
    with pytest.warns(UserWarning, match=r"kitchen/again is the folder .*photos again "
                                         r"\(a link\): not read twice"):
        idx = load_image_folder(root)
    assert sorted(idx["label"].tolist()) == ["corridor"] * 3 + ["kitchen"]
    assert idx.skipped == []
    # two names for one folder: its images are not read twice, nor under two rooms
    (root / "hall").symlink_to(elsewhere, target_is_directory=True)
    with pytest.warns(UserWarning, match=r"photos/hall is the folder .*photos/corridor "
                                         "again"):
        idx = load_image_folder(root)
    assert sorted(idx["label"].tolist()) == ["corridor"] * 3 + ["kitchen"]
    # a link to a room of the tree, sorting before it: the room keeps its own name
    (root / "cuisine").symlink_to(root / "kitchen", target_is_directory=True)
    with pytest.warns(UserWarning, match=r"photos/cuisine is a link to .*photos/kitchen, a "
                                         "folder of the tree read under its own name"):
        idx = load_image_folder(root)
    assert sorted(idx["label"].tolist()) == ["corridor"] * 3 + ["kitchen"]


def test_hidden_folders_and_files_are_no_rooms(tmp_path):
    """A notebook's .ipynb_checkpoints/ inside the data became a room of that name;
    hidden entries and __MACOSX/ are left out of an image folder."""
    for room in ("kitchen", ".ipynb_checkpoints", "__MACOSX"):
        (tmp_path / room).mkdir()
        (tmp_path / room / "1.jpg").write_bytes(b"")
    (tmp_path / "kitchen" / "._1.jpg").write_bytes(b"")
    (tmp_path / "kitchen" / ".cache").mkdir()
    (tmp_path / "kitchen" / ".cache" / "2.jpg").write_bytes(b"")
    idx = load_image_folder(tmp_path)
    assert idx["label"].tolist() == ["kitchen"] and idx.skipped == []
    assert [s.rsplit("/", 1)[1] for s in idx["source"]] == ["1.jpg"]


def test_manifest_rows_that_do_not_parse_are_skipped_not_relabelled(tmp_path):
    """An unquoted comma gave 'office' for 'office, 2nd floor' (the rest thrown away), an
    unclosed quote swallowed the next row into a label with a line break; both rows are
    now skipped and recorded. A file that is not UTF-8 is an error naming it."""
    (tmp_path / "img").mkdir()
    for n in "abcd":
        (tmp_path / "img" / f"{n}.jpg").write_bytes(b"")
    (tmp_path / "m.csv").write_text('path,label\nimg/a.jpg,office, 2nd floor\n'
                                    'img/b.jpg,kitchen\nimg/c.jpg,"corridor\n'
                                    'img/d.jpg,corridor\n')
    with pytest.warns(FrameSkippedWarning) as caught:
        idx = load_manifest(tmp_path / "m.csv")
    assert idx["label"].tolist() == ["kitchen"]
    reasons = [r["reason"] for r in idx.skipped]
    assert "line 2 has 3 fields, its header 2" in reasons[0]
    assert "line break" in reasons[1] and len(caught) == 2
    (tmp_path / "dir.csv").write_text("path,label\nimg,kitchen\nimg/a.jpg,kitchen\n")
    with pytest.warns(FrameSkippedWarning, match="line 2 names a folder, not an image"):
        assert len(load_manifest(tmp_path / "dir.csv")) == 1
    (tmp_path / "latin.csv").write_bytes("path,label\nimg/a.jpg,Küche\n".encode("latin-1"))
    with pytest.raises(InputError, match=r"latin.csv is not UTF-8 text \(byte 22"):
        load_manifest(tmp_path / "latin.csv")


def test_manifest_padding_and_labels_of_every_script_are_kept(tmp_path):
    """A second review of the checks above: empty fields after the header's (a trailing
    comma, a spreadsheet's padding) hold nothing and the row is kept; a no-break space
    or a zero-width joiner (Persian, emoji) is no control character."""
    (tmp_path / "img").mkdir()
    for n in "abcd":
        (tmp_path / "img" / f"{n}.jpg").write_bytes(b"")
    labels = ["Room\u00a0101", "\u0622\u0634\u200c\u062e\u0627\u0646\u0647",
              "\U0001f469\u200d\U0001f373 kitchen", "CR"]
    (tmp_path / "m.csv").write_text("path,label\n" + "".join(
        f"img/{n}.jpg,{label},{',' * k}\n" for k, (n, label) in enumerate(zip("abcd", labels,
                                                                            strict=True))),
        encoding="utf-8")
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert load_manifest(tmp_path / "m.csv")["label"].tolist() == labels


def test_split_folders_beside_an_unlabelled_test_folder_are_refused(tmp_path):
    """root/train/<room>/ beside root/test/<images> (an unlabelled test set)."""
    for room in ("kitchen", "office"):
        (tmp_path / "train" / room).mkdir(parents=True)
        (tmp_path / "train" / room / "1.jpg").write_bytes(b"")
    (tmp_path / "test").mkdir()
    (tmp_path / "test" / "1.jpg").write_bytes(b"")
    with pytest.raises(ValueError, match="split folders test, train"):
        load_image_folder(tmp_path)


def test_a_long_manifest_that_is_not_utf8_names_the_right_byte_and_line(tmp_path):
    (tmp_path / "img").mkdir()
    (tmp_path / "img" / "a.jpg").write_bytes(b"")
    text = "path,label\n" + "img/a.jpg,kitchen\n" * 3000 + "img/a.jpg,K\u00fcche\n"
    (tmp_path / "m.csv").write_bytes(text.encode("latin-1"))
    where = len("path,label\n" + "img/a.jpg,kitchen\n" * 3000 + "img/a.jpg,K")
    with pytest.raises(InputError, match=f"not UTF-8 text \\(byte {where}, line 3002"):
        load_manifest(tmp_path / "m.csv")
