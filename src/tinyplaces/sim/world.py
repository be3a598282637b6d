"""Build a simulated COLD world on disk: :func:`simulate`.

Layout written (the layout of the real COLD tars, so :func:`tinyplaces.datasets.load_cold`
reads it unchanged)::

    OUT/
      world.json                          written last: settings, version, frame counts
      sim-freiburg/
        seq1_cloudy1/
          std_cam/t<time>_x<x>_y<y>_a<heading>.jpeg
          localization/places.lst         "<image file name> <room label>" per frame
        seq1_night1/ ...
      sim-ljubljana/ ...
      sim-saarbruecken/ ...

Lab folders are named ``sim-<lab>`` so that no result can be mistaken for the real
database.
"""

import json
import logging
import multiprocessing as mp
import os
import shutil
import zlib
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from functools import lru_cache
from pathlib import Path
from queue import Empty

import numpy as np

from tinyplaces._progress import report
from tinyplaces.exceptions import InputError, InputNotFoundError
from tinyplaces.sim import labs as lb
from tinyplaces.sim import light as lt
from tinyplaces.sim import plan as pl
from tinyplaces.sim import render as rd
from tinyplaces.sim import textures as tx
from tinyplaces.sim import tour as tr

logger = logging.getLogger(__name__)

SIM_VERSION = 3  # bump whenever the same settings would render other bytes
MANIFEST = "world.json"
LAB_NAMES = tuple(lb.LABS)

DEFAULT_WORLD = {
    "labs": LAB_NAMES,
    "sequences": tuple(f"seq1_{c}{k}" for c in lt.CONDITIONS for k in (1, 2)),
    "image_size": (640, 480),
}
"""Three labs, Part A path 1, two runs under each illumination: the paper's protocol
(train on one sequence, test on the others of the lab under each illumination)."""

QUICK_WORLD = {
    "labs": ("saarbruecken",),
    "sequences": tuple(f"seq4_{c}{k}" for c in lt.CONDITIONS for k in (1, 2)),
    "image_size": (160, 120),
}
"""One lab, two runs under each illumination of a Part B path (saarbruecken's path 4:
five rooms, 46% of the frames in the corridor, the fewest faces to render), 160x120
images (tiny images are 32x24): about 7300 frames built in well under a minute."""


def _seed(*parts):
    """A SeedSequence from ints and names (names via CRC-32, stable across runs)."""
    ent = [
        int(p) if isinstance(p, (int, np.integer)) else zlib.crc32(str(p).encode()) for p in parts
    ]
    return np.random.SeedSequence(ent)


def parse_sequence(name):
    """``"seq1_cloudy2"`` -> (1, "cloudy", 2); ValueError naming the expected form."""
    import re

    m = re.fullmatch(r"seq(\d+)_([a-z]+)(\d+)", name)
    if not m or m.group(2) not in lt.CONDITIONS:
        raise InputError(
            f"Sequence name {name!r} is not of the form seq<path>_<condition><k> "
            f"with a condition in {list(lt.CONDITIONS)} (e.g. 'seq1_cloudy1')."
        )
    return int(m.group(1)), m.group(2), int(m.group(3))


@lru_cache(maxsize=4)
def _static_scene(lab, part, random_state):
    rng = np.random.default_rng(_seed(random_state, "plan", lab, part))
    return pl.build_plan(lab, part, rng)


def _dress(scene, rng, on_path):
    """Per-run objects: door leaves (open on the path, else at random), chairs moved a
    little or a lot, people standing in the corridor and at desks."""
    d = scene.density
    st = scene.style
    out = []
    mk = tx.make_texture
    tmp = pl.Scene(
        scene.lab,
        scene.part,
        st,
        scene.height,
        scene.rooms,
        scene.doors,
        out,
        [],
        [],
        scene.bounds,
        d,
    )
    for k, dr in enumerate(scene.doors):
        if not dr.leaf:
            continue
        drng = np.random.default_rng(_seed(0, "door", scene.lab, k))  # same leaf every run
        tex = mk(drng, "door", lb.DOOR_H * d, dr.width * d, d, color=st["door"])
        side = mk(drng, "panel", lb.DOOR_H * d, 6, d, color=st["door"])
        is_open = dr.b in on_path or rng.random() < 0.5
        w = dr.width - 0.02
        if not is_open:
            heading = np.pi / 2 if dr.axis == "x" else 0.0
            pl.add_box(
                tmp,
                dr.a,
                dr.x,
                dr.y,
                w,
                0.04,
                heading,
                0.0,
                lb.DOOR_H,
                tex,
                side=side,
                top=st["door"],
            )
            continue
        # open: swung 90 degrees into room b against the hinge jamb
        inward = np.sign(dr.pb[1] - dr.y) if dr.axis == "x" else np.sign(dr.pb[0] - dr.x)
        if dr.axis == "x":
            hx = dr.x - dr.width / 2 + 0.03
            cy = dr.y + inward * (lb.WALL / 2 + w / 2)
            pl.add_box(
                tmp, dr.b, hx, cy, w, 0.04, 0.0, 0.0, lb.DOOR_H, tex, side=side, top=st["door"]
            )
        else:
            hy = dr.y - dr.width / 2 + 0.03
            cx = dr.x + inward * (lb.WALL / 2 + w / 2)
            pl.add_box(
                tmp,
                dr.b,
                cx,
                hy,
                w,
                0.04,
                np.pi / 2,
                0.0,
                lb.DOOR_H,
                tex,
                side=side,
                top=st["door"],
            )
    people = []
    for room, cx, cy, heading in scene.chairs:
        if rng.random() < 0.12:
            people.append((room, cx, cy))
            continue
        if rng.random() < 0.2:  # pushed away from the desk
            cx += 0.3 * np.cos(heading)
            cy += 0.3 * np.sin(heading)
        heading += rng.normal(0, 0.4)
        cx += rng.normal(0, 0.06)
        cy += rng.normal(0, 0.06)
        crng = np.random.default_rng(_seed(1, "chair", room, round(cx, 1)))
        col = (0.12, 0.12, 0.14) if crng.random() < 0.6 else (0.2, 0.25, 0.45)
        seat = mk(crng, "panel", 0.1 * d, 0.45 * d, d, color=col)
        pl.add_box(tmp, room, cx, cy, 0.45, 0.45, heading, 0.38, 0.48, seat, top=col)
        pl.add_box(
            tmp,
            room,
            cx,
            cy,
            0.06,
            0.06,
            heading,
            0.0,
            0.38,
            mk(crng, "panel", 0.38 * d, 6, d, color=(0.2, 0.2, 0.2)),
            top=col,
        )
        bx, by = cx + 0.2 * np.cos(heading), cy + 0.2 * np.sin(heading)
        pl.add_box(
            tmp,
            room,
            bx,
            by,
            0.45,
            0.06,
            heading + np.pi,
            0.5,
            0.95,
            mk(crng, "panel", 0.45 * d, 0.45 * d, d, color=col),
            top=col,
        )
    cr = scene.rooms["CR"]
    for _ in range(int(rng.integers(0, 4))):  # people in the corridor, near a wall
        px = rng.uniform(cr.x0 + 1.0, cr.x1 - 1.0)
        py = cr.y0 + 0.3 if rng.random() < 0.5 else cr.y1 - 0.3
        if any(abs(px - dr.x) < 1.0 for dr in scene.doors if dr.axis == "x"):
            continue
        people.append(("CR", px, py))
    for room, px, py in people:
        prng = np.random.default_rng(rng.integers(2**32))
        h = prng.uniform(1.55, 1.75)
        pl.add_box(
            tmp,
            room,
            px,
            py,
            0.42,
            0.26,
            prng.uniform(-np.pi, np.pi),
            0.0,
            h,
            mk(prng, "person", h * d, 0.42 * d, d),
            top=(0.2, 0.2, 0.2),
        )
        pl.add_box(
            tmp,
            room,
            px,
            py,
            0.19,
            0.2,
            prng.uniform(-np.pi, np.pi),
            h,
            h + 0.23,
            mk(prng, "head", 0.23 * d, 0.2 * d, d),
            top=(0.2, 0.15, 0.1),
        )
    return out


_REPORT_EVERY = 20  # frames written between two progress reports of a sequence


def _fmt(fmt, v):
    return fmt % v


def frame_name(t, x, y, a, fmt):
    return f"t{t:0.6f}_x{_fmt(fmt, x)}_y{_fmt(fmt, y)}_a{_fmt(fmt, a)}.jpeg"


def _journey(lab, sequence, settings):
    """What the robot does in one sequence, before anything is rendered.

    Returns the static scene, the run's dynamic objects and the frames (poses
    ``(n, 4)``: x, y, heading, turn rate; room labels ``(n,)``; odometry ``(n, 3)``;
    timestamps ``(n,)``); ``max_frames`` truncates the tour.
    """
    path, cond, k = parse_sequence(sequence)
    part = pl.path_part(lab, path)
    spec = lb.LABS[lab]
    rs = settings["random_state"]
    scene = _static_scene(lab, part, rs)
    rng = np.random.default_rng(_seed(rs, "run", lab, sequence))
    runs = spec["parts"][part]["paths"][path]
    on_path = {code for code, _ in runs}
    dyn = _dress(scene, rng, on_path)
    poses = tr.tour(scene, runs, spec["speed"], spec["turn_rate"], rng)
    if settings.get("max_frames"):
        poses = poses[: settings["max_frames"]]
    labels = tr.label_frames(scene, poses)
    odo = tr.odometry(poses, rng)
    day = {"cloudy": 0, "night": 1, "sunny": 2}[cond]
    start = 1152000000.0 + 86400 * (3 * (k - 1) + day) + 3600 * (path - 1) + rng.uniform(0, 3000)
    if cond == "night":
        start += 12 * 3600
    times = tr.timestamps(len(poses), rng, start)
    return scene, dyn, poses, labels, odo, times


def count_frames(lab, sequence, settings):
    """Number of frames :func:`render_sequence` writes for ``lab``/``sequence`` (the tour
    is planned, nothing rendered: well under a second once the lab's plan is built)."""
    return len(_journey(lab, sequence, settings)[2])


def render_sequence(lab, sequence, out, settings, on_frames=None):
    """Render one sequence into ``out/sim-<lab>/<sequence>``; returns its summary.

    ``on_frames(n)``, when given, is called as frames are written, ``n`` being the number
    written since its last call (every few frames, then once at the end).
    """
    cond = parse_sequence(sequence)[1]
    spec = lb.LABS[lab]
    rs = settings["random_state"]
    scene, dyn, poses, labels, odo, times = _journey(lab, sequence, settings)
    baked = rd.bake(scene, scene.surfaces + dyn, cond)
    w, h = settings["image_size"]
    scale = settings["render_scale"]
    rw, rh = max(int(round(w * scale)), 8), max(int(round(h * scale)), 6)
    cam = rd.Camera(np.random.default_rng(_seed(rs, "camera", lab, sequence)), rw, rh, cond)
    seq_dir = Path(out) / f"sim-{lab}" / sequence
    img_dir = seq_dir / "std_cam"
    loc_dir = seq_dir / "localization"
    if seq_dir.exists():
        shutil.rmtree(seq_dir)
    img_dir.mkdir(parents=True)
    loc_dir.mkdir(parents=True)
    fmt = spec["name_format"]
    lines = []
    # one set of buffers for every frame: fresh ones would cost page faults each time
    idx = np.empty((rh, rw), np.int32)
    img = np.empty((rh, rw, 3), np.uint8)
    big = np.empty((2 * rh, 2 * rw, 4), np.uint8)   # RGBX, see rd.encode_jpeg
    for i in range(len(poses)):
        x, y, th, om = poses[i]
        rd.bank_index(baked, x, y, th, rw, rh, out=idx)
        cam.develop_index(baked.bank, idx, om, out=img)
        name = frame_name(times[i], odo[i, 0], odo[i, 1], odo[i, 2], fmt)
        data = rd.encode_jpeg(img, (w, h), settings["jpeg_quality"], buffer=big)
        (img_dir / name).write_bytes(data)
        lines.append(f"{name} {labels[i]}")
        if on_frames is not None and (i + 1) % _REPORT_EVERY == 0:
            on_frames(_REPORT_EVERY)
    if on_frames is not None and len(poses) % _REPORT_EVERY:
        on_frames(len(poses) % _REPORT_EVERY)
    tmp = loc_dir / "places.lst.part"
    tmp.write_text("\n".join(lines) + "\n")
    os.replace(tmp, loc_dir / "places.lst")
    counts = {}
    for lab_ in labels:
        counts[lab_] = counts.get(lab_, 0) + 1
    return {
        "lab": f"sim-{lab}",
        "sequence": sequence,
        "frames": len(poses),
        "labels": dict(sorted(counts.items())),
    }


def _settings(
    quick,
    labs,
    conditions,
    sequences,
    image_size,
    random_state,
    render_scale,
    jpeg_quality,
    max_frames,
):
    preset = QUICK_WORLD if quick else DEFAULT_WORLD
    labs = tuple(preset["labs"] if labs is None else labs)
    for lab in labs:
        name = lab[4:] if lab.startswith("sim-") else lab
        if name not in lb.LABS:
            raise InputError(f"Unknown lab {lab!r}; expected some of {list(LAB_NAMES)}.")
    labs = tuple(lab[4:] if lab.startswith("sim-") else lab for lab in labs)
    seqs = tuple(preset["sequences"] if sequences is None else sequences)
    for s in seqs:
        parse_sequence(s)
    if conditions is not None:
        for c in conditions:
            lt.check_condition(c)
        seqs = tuple(s for s in seqs if parse_sequence(s)[1] in conditions)
    if not seqs:
        raise InputError("No sequence left to simulate: check 'sequences' and 'conditions'.")
    for lab in labs:
        for s in seqs:
            pl.path_part(lab, parse_sequence(s)[0])
    size = tuple(int(v) for v in (preset["image_size"] if image_size is None else image_size))
    if len(size) != 2 or min(size) < 8:
        raise InputError(
            f"image_size must be (width, height) of at least 8 pixels; got {image_size!r}."
        )
    if not 0.05 <= float(render_scale) <= 1.0:
        raise InputError(f"render_scale must be in [0.05, 1]; got {render_scale!r}.")
    if max_frames is not None and int(max_frames) < 1:
        raise InputError(f"max_frames must be a positive integer or None; got {max_frames!r}.")
    return {
        "version": SIM_VERSION,
        "labs": list(labs),
        "sequences": list(seqs),
        "image_size": list(size),
        "random_state": int(random_state),
        "render_scale": float(render_scale),
        "jpeg_quality": int(jpeg_quality),
        "max_frames": None if max_frames is None else int(max_frames),
    }


def read_manifest(root):
    """The ``world.json`` of a simulated world as a dict; FileNotFoundError if absent."""
    p = Path(root) / MANIFEST
    if not p.is_file():
        raise InputNotFoundError(
            f"{p} not found: {root} is not a complete simulated world "
            f"(world.json is written last, after every sequence)."
        )
    return json.loads(p.read_text())


def world_is_complete(root, **kwargs):
    """Whether ``root`` holds a complete world built with the same settings.

    ``kwargs`` are :func:`simulate`'s settings (``quick``, ``labs``, ``sequences``...);
    ``n_jobs``, ``verbose`` and ``reuse`` are accepted and ignored. The check reads
    ``world.json`` (written last) and counts the lines of each ``places.lst``; it does
    not open the images.
    """
    try:
        man = read_manifest(root)
    except (FileNotFoundError, json.JSONDecodeError):
        return False
    want = _settings(**_settings_kwargs(kwargs))
    if man.get("settings") != want:
        return False
    for s in man.get("summary", []):
        p = Path(root) / s["lab"] / s["sequence"] / "localization" / "places.lst"
        if not p.is_file():
            return False
        with open(p) as fh:
            if sum(1 for _ in fh) != s["frames"]:
                return False
    return True


def _settings_kwargs(kw):
    base = {
        "quick": False,
        "labs": None,
        "conditions": None,
        "sequences": None,
        "image_size": None,
        "random_state": 0,
        "render_scale": 0.5,
        "jpeg_quality": 82,
        "max_frames": None,
    }
    kw = {k: v for k, v in kw.items() if k not in ("n_jobs", "verbose", "reuse")}
    unknown = set(kw) - set(base)
    if unknown:
        raise TypeError(f"Unknown setting(s) {sorted(unknown)}; expected some of {sorted(base)}.")
    base.update(kw)
    return base


PLANNING = "planning the simulated world"
RENDERING = "rendering the simulated world"
"""Stages of :func:`simulate` reported to :func:`tinyplaces._progress.report`: the
robot's tours (sequences planned of all), then the frames (written of all)."""


class _FramesWritten:
    """Counts the frames written and reports them (:data:`RENDERING`): ``self(n)``."""

    def __init__(self, total):
        self.done, self.total = 0, total
        report(RENDERING, 0, total)

    def __call__(self, n):
        self.done = min(self.done + n, self.total)
        report(RENDERING, self.done, self.total)


_frames_queue = None  # in a worker process: where it puts the number of frames written


def _start_worker(queue):
    global _frames_queue
    _frames_queue = queue


def _render_in_worker(lab, sequence, out, settings):
    return render_sequence(lab, sequence, out, settings, on_frames=_frames_queue.put)


def _render_in_workers(tasks, root, settings, n_jobs, written, verbose):
    """Render ``tasks`` in ``n_jobs`` processes; this process collects the frame counts
    they send and reports them through ``written``. Returns the summaries in task order."""
    ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else None)
    queue = ctx.Queue()

    def collect():
        n = 0
        while True:
            try:
                n += queue.get_nowait()
            except Empty:
                break
        if n:
            written(n)

    with ProcessPoolExecutor(
        n_jobs, mp_context=ctx, initializer=_start_worker, initargs=(queue,)
    ) as ex:
        futs = [ex.submit(_render_in_worker, lab, s, str(root), settings) for lab, s in tasks]
        pending = set(futs)
        while pending:
            finished, pending = wait(pending, timeout=0.25, return_when=FIRST_COMPLETED)
            collect()
            for f in finished:
                if f.exception() is not None:  # stop at the first failure
                    for g in pending:
                        g.cancel()
                _log_sequence(verbose, f.result())
    # counts still in the queue when the last sequence ended
    if written.done < written.total:
        written(written.total - written.done)
    queue.close()
    return [f.result() for f in futs]


def _log_sequence(verbose, summary):
    if verbose:
        logger.info(
            "simulated %s/%s: %d frames", summary["lab"], summary["sequence"], summary["frames"]
        )


def simulate(
    out,
    *,
    quick=False,
    labs=None,
    conditions=None,
    sequences=None,
    image_size=None,
    random_state=0,
    n_jobs=None,
    verbose=0,
    render_scale=0.5,
    jpeg_quality=82,
    max_frames=None,
    reuse=True,
):
    """Render a simulated COLD world (robot image sequences of labelled rooms) into ``out``.

    Parameters
    ----------
    out : str or Path
        Root folder of the world (created). See the module docstring for the layout.
    quick : bool, default=False
        Use :data:`QUICK_WORLD` (one lab, path 4, five rooms, 160x120) instead of
        :data:`DEFAULT_WORLD` (three labs, path 1, 640x480) for every setting left at None.
    labs : sequence of str, optional
        Labs among ``freiburg``, ``ljubljana``, ``saarbruecken`` (``sim-`` prefix allowed).
    conditions : sequence of str, optional
        Keep only the sequences under these illuminations (``cloudy``, ``night``, ``sunny``).
    sequences : sequence of str, optional
        Sequence names ``seq<path>_<condition><k>`` as in COLD (path 1, 2: Part A; 3, 4:
        Part B; freiburg has paths 1-3, ljubljana 1-2, saarbruecken 1-4). Default: the
        preset's ``seq1_{cloudy,night,sunny}{1,2}`` (quick: ``seq4_...``).
    image_size : (int, int), optional
        (width, height) of the JPEG files; default 640x480 (quick: 160x120).
    random_state : int, default=0
        Seed of everything: floor plans, textures, tours, people, noise. The same seed and
        settings give the same bytes, whatever ``n_jobs``.
    n_jobs : int, optional
        Processes rendering sequences in parallel; None or -1: all CPUs.
    verbose : int, default=0
        Log one line per finished sequence (``logging`` INFO) when > 0.
    render_scale : float, default=0.5
        The scene is ray-cast at ``render_scale * image_size`` and resized (bilinear) to
        ``image_size``; 0.5 keeps the default world within its time budget.
    jpeg_quality : int, default=82
        JPEG quality of the files.
    max_frames : int, optional
        Truncate every sequence to its first ``max_frames`` frames (small test worlds).
    reuse : bool, default=True
        Return at once if ``out`` already holds a complete world with these settings.

    Returns
    -------
    root : Path
        ``out``, now holding the world and its ``world.json`` manifest.

    Notes
    -----
    Determinism holds for the same NumPy, SciPy and Pillow/libjpeg versions. Frames per
    sequence, room shares and dwell times follow the real COLD cloudy1 runs of each path
    (see :mod:`tinyplaces.sim.labs`); :func:`tinyplaces.sim.compare_to_real` reports them.

    References
    ----------
    M. M. Ullah et al., "The COLD Database", KTH technical report, 2007.

    Examples
    --------
    >>> import tempfile
    >>> from tinyplaces.sim import simulate
    >>> root = simulate(tempfile.mkdtemp(), labs=["saarbruecken"], sequences=["seq1_night1"],
    ...                 image_size=(64, 48), max_frames=3, n_jobs=1)
    >>> sorted(p.name for p in root.iterdir())
    ['sim-saarbruecken', 'world.json']
    """
    settings = _settings(
        quick,
        labs,
        conditions,
        sequences,
        image_size,
        random_state,
        render_scale,
        jpeg_quality,
        max_frames,
    )
    root = Path(out)
    kw = {
        "quick": quick,
        "labs": labs,
        "conditions": conditions,
        "sequences": sequences,
        "image_size": image_size,
        "random_state": random_state,
        "render_scale": render_scale,
        "jpeg_quality": jpeg_quality,
        "max_frames": max_frames,
    }
    if reuse and world_is_complete(root, **kw):
        return root
    root.mkdir(parents=True, exist_ok=True)
    (root / MANIFEST).unlink(missing_ok=True)
    tasks = [(lab, s) for lab in settings["labs"] for s in settings["sequences"]]
    # sequences of an earlier world with other settings would be read as part of this one
    wanted = {f"sim-{lab}/{s}" for lab, s in tasks}
    for old in sorted(root.glob("sim-*/seq*_*")):
        if old.is_dir() and f"{old.parent.name}/{old.name}" not in wanted:
            logger.warning("removing %s: not part of the world being built", old)
            shutil.rmtree(old)
    n_jobs = (os.cpu_count() or 1) if n_jobs in (None, -1) else int(n_jobs)
    if n_jobs < 1:
        raise InputError(f"n_jobs must be a positive integer, -1 or None; got {n_jobs}.")
    n_jobs = min(n_jobs, len(tasks))
    frames = {}
    for i, (lab, s) in enumerate(tasks):  # plans built here are shared by forked workers
        frames[lab, s] = count_frames(lab, s, settings)
        report(PLANNING, i + 1, len(tasks))
    tasks.sort(key=lambda t: -frames[t])  # longest first for load balance
    rd.warm_up()  # compiled here once: forked workers inherit the code
    written = _FramesWritten(sum(frames.values()))
    if n_jobs == 1:
        summary = []
        for lab, s in tasks:
            summary.append(render_sequence(lab, s, root, settings, on_frames=written))
            _log_sequence(verbose, summary[-1])
    else:
        summary = _render_in_workers(tasks, root, settings, n_jobs, written, verbose)
    summary.sort(key=lambda s: (s["lab"], s["sequence"]))
    manifest = {
        "format": "tinyplaces-simulated-cold",
        "simulated": True,
        "note": "Simulated data: not the real COLD database.",
        "settings": settings,
        "summary": summary,
    }
    tmp = root / (MANIFEST + ".part")
    tmp.write_text(json.dumps(manifest, indent=1))
    os.replace(tmp, root / MANIFEST)
    return root
