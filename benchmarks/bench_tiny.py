"""Frames a second from 640x480 JPEGs to 32x24 tiny images: tinyplaces vs plain Pillow.

    python benchmarks/bench_tiny.py [--frames 600] [--quality 85] [--noise 2]
                                    [--store-frames 8000] [--repeat 3]

The frames are real room photographs (../shared/data/places365-rooms, when present)
upscaled to 640x480 with a little sensor-like noise, else synthetic scenes; their mean
file size is reported, since JPEG decode time grows with it. Compared, in one run, on
1 and 2 workers, in interleaved rounds (best of ``--repeat``):

- ``tinyplaces``: :func:`tinyplaces.preprocessing.tiny_images` (reduced-scale JPEG
  decode + exact area average), threads; with simplejpeg installed, also
  ``tinyplaces_pillow_decoder`` (its simplejpeg path off: Pillow's draft mode decodes);
- ``limit_pillow_draft`` and ``limit_simplejpeg``: the decoder's limit, the bare
  reduced-scale luma decode of the same files (read + decode, nothing kept), threads;
  the faster is the limit the targets measure tinyplaces against (at least 90% of it
  on 2 workers, and at least 1,500 frames/s);
- ``pillow``: what a user writes without it, ``Image.open(p).convert("L").resize((32,
  24))`` (full decode, default resampling), with threads and with processes; the
  faster of the two is the peer figure.

``--store-frames M`` also times ``tinyfy`` end to end (COLD layout, one tar per
sequence, real places.lst names when present) on M frames and extrapolates linearly to
the 80,369 frames of the real COLD. Prints ratios, writes JSON to
benchmarks/results/bench_tiny.json, asserts nothing about time.
"""

import argparse
import io
import json
import os
import platform
import statistics
import sys
import tarfile
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from pathlib import Path

import numpy as np
from PIL import Image

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT / ".." / "shared" / "data"
COLD_FRAMES = 80369


def make_frames(n, quality, noise, seed=0):
    rng = np.random.default_rng(seed)
    photos = sorted((SHARED / "places365-rooms" / "train").glob("*/*.jpg"))
    photos = photos[:: max(1, len(photos) // n)][:n]
    out = []
    for k in range(n):
        if photos:
            im = Image.open(photos[k % len(photos)]).convert("RGB").resize((640, 480),
                                                                          Image.BICUBIC)
            arr = np.asarray(im, dtype=np.float32)
        else:
            yy, xx = np.mgrid[0:480, 0:640]
            base = 128 + 70 * np.sin(xx / (7 + k % 9)) * np.cos(yy / (11 + k % 5))
            arr = np.stack([base, 0.8 * base, 255 - base], -1).astype(np.float32)
        arr = arr + rng.normal(0, noise, arr.shape)
        buf = io.BytesIO()
        Image.fromarray(np.clip(arr, 0, 255).astype(np.uint8)).save(buf, "JPEG",
                                                                     quality=quality)
        out.append(buf.getvalue())
    return out


def pillow_one(path):
    return np.asarray(Image.open(path).convert("L").resize((32, 24)))


def pillow_chunk(paths):
    return [pillow_one(p) for p in paths]


def run_chunked(fn, paths, workers, kind="threads"):
    """``fn`` over chunks of 64 paths on ``workers`` threads (or processes)."""
    if workers == 1:
        return fn(paths)
    chunks = [paths[i:i + 64] for i in range(0, len(paths), 64)]
    pool = (ThreadPoolExecutor if kind == "threads" else ProcessPoolExecutor)(workers)
    with pool:
        return [r for part in pool.map(fn, chunks) for r in part]


def bare_pillow_chunk(paths):
    """The decoder's limit with Pillow: read the file, reduced-scale luma decode (draft
    mode at the scale tinyplaces picks), nothing else."""
    from tinyplaces.preprocessing.tiny import crop_box, jpeg_scale

    out = []
    for p in paths:
        with open(p, "rb") as f:
            im = Image.open(io.BytesIO(f.read()))
        s = jpeg_scale(*im.size, crop_box(*im.size))
        im.draft("L", (-(-im.size[0] // s), -(-im.size[1] // s)))
        im.load()
        out.append(im.size)
    return out


def bare_simplejpeg_chunk(paths):
    """The decoder's limit with simplejpeg: read the file, reduced-scale luma decode."""
    import simplejpeg

    from tinyplaces.preprocessing.tiny import crop_box, jpeg_scale

    out = []
    for p in paths:
        with open(p, "rb") as f:
            data = f.read()
        h, w, _, _ = simplejpeg.decode_jpeg_header(data)
        s = jpeg_scale(w, h, crop_box(w, h))
        out.append(simplejpeg.decode_jpeg(data, colorspace="GRAY", min_height=-(-h // s),
                                          min_width=-(-w // s)).shape)
    return out


def timed(fn):
    """(wall s, CPU s: all threads of this process, plus children for process pools).
    Per CPU-second rates hold up on a loaded machine, where 2 workers may get 1 core."""
    c0 = time.process_time() + _children_cpu()
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t, time.process_time() + _children_cpu() - c0


def _children_cpu():
    t = os.times()
    return t.children_user + t.children_system


def _without_simplejpeg(fn):
    """``fn`` with tinyplaces' simplejpeg path switched off (Pillow decodes)."""
    from tinyplaces.preprocessing import tiny

    def run():
        saved, tiny._simplejpeg = tiny._simplejpeg, None
        try:
            return fn()
        finally:
            tiny._simplejpeg = saved
    return run


def bench_decode(paths, repeat):
    """Every contender on 1 and 2 workers, in interleaved rounds (a drift of the shared
    machine's speed then touches all alike); best and median of ``repeat`` rounds."""
    from tinyplaces.preprocessing import tiny, tiny_images

    items = [(str(p), "") for p in paths]
    n = len(paths)
    tiny_images(items[:32], n_jobs=1)  # warm caches
    runs = {}
    for w in (1, 2):
        runs[f"tinyplaces_{w}"] = (w, lambda w=w: tiny_images(items, n_jobs=w))
        if tiny._simplejpeg is not None:
            runs[f"tinyplaces_pillow_decoder_{w}"] = (w, _without_simplejpeg(
                lambda w=w: tiny_images(items, n_jobs=w)))
        runs[f"limit_pillow_draft_{w}"] = (w, lambda w=w: run_chunked(bare_pillow_chunk,
                                                                      paths, w))
        if tiny._simplejpeg is not None:
            runs[f"limit_simplejpeg_{w}"] = (w, lambda w=w: run_chunked(
                bare_simplejpeg_chunk, paths, w))
        for kind in ["threads"] if w == 1 else ["threads", "processes"]:
            runs[f"pillow_{kind}_{w}"] = (w, lambda w=w, k=kind: run_chunked(
                pillow_chunk, paths, w, k))
    walls = {k: [] for k in runs}
    cpus = {k: [] for k in runs}
    for _ in range(repeat):
        for k, (_, fn) in runs.items():
            wall, cpu = timed(fn)
            walls[k].append(wall)
            cpus[k].append(cpu)
    rows = {}
    for k, (w, _) in runs.items():
        best = int(np.argmin(walls[k]))
        rows[k] = {"workers": w, "frames_per_s": n / walls[k][best],
                   "frames_per_s_median": n / statistics.median(walls[k]),
                   "frames_per_cpu_s": n / min(cpus[k])}  # the least CPU of any round
    return rows


def accuracy(datas):
    """|fast - full decode| of the tiny images, in gray levels (0..255)."""
    from tinyplaces.preprocessing import tiny_image

    d = np.array([np.abs(tiny_image(x, fast=True).astype(int)
                         - tiny_image(x, fast=False).astype(int)) for x in datas[:100]])
    return {"mean_abs_gray_levels": float(d.mean()), "max_abs_gray_levels": int(d.max())}


def bench_store(datas, n_frames, workdir):
    from tinyplaces.preprocessing import tinyfy

    lists = sorted((SHARED / "cold-meta" / "places").glob("*/*/localization/places.lst"))
    names = []
    for lst in lists:
        lab, seq = lst.parents[2].name, lst.parents[1].name
        names += [(lab, seq, line) for line in lst.read_text().splitlines() if line.strip()]
    if not names:
        names = [("freiburg", f"seq{1 + i // 2000 % 4}_cloudy{1 + i // 8000}",
                  f"t{i}.000000_x0.0_y0.0_a0.0.jpeg CR-A") for i in range(n_frames)]
    base, runs = list(names), [(c, k) for k in range(1, 10) for c in ("sunny", "night",
                                                                       "cloudy")]
    runs.remove(("cloudy", 1))
    while len(names) < n_frames:  # more frames than the real lists: other runs
        cond, k = runs.pop(0)
        names += [(lab, seq.replace("cloudy1", f"{cond}{k}"), line) for lab, seq, line in base]
    names = names[:n_frames]
    root = Path(workdir) / "cold"
    t0 = time.perf_counter()
    by_seq = {}
    for i, (lab, seq, line) in enumerate(names):
        by_seq.setdefault((lab, seq), []).append((i, line))
    for (lab, seq), lines in by_seq.items():
        (root / lab).mkdir(parents=True, exist_ok=True)
        with tarfile.open(root / lab / f"{seq}.tar", "w") as tf:
            text = ("\n".join(line for _, line in lines) + "\n").encode()
            for name, data in [(f"{seq}/localization/places.lst", text)] + [
                    (f"{seq}/std_cam/{line.rsplit(None, 1)[0]}", datas[i % len(datas)])
                    for i, line in lines]:
                info = tarfile.TarInfo(name)
                info.size = len(data)
                tf.addfile(info, io.BytesIO(data))
    write_s = time.perf_counter() - t0
    t0, c0 = time.perf_counter(), time.process_time()
    store = tinyfy(root, Path(workdir) / "store", n_jobs=-1)
    total, cpu = time.perf_counter() - t0, time.process_time() - c0
    t0 = time.perf_counter()
    tinyfy(root, Path(workdir) / "store")
    reuse = time.perf_counter() - t0
    return {"frames": len(store), "sequences": len(by_seq), "write_tree_s": write_s,
            "tinyfy_s": total, "frames_per_s": len(store) / total, "tinyfy_cpu_s": cpu,
            "frames_per_cpu_s": len(store) / cpu,
            "up_to_date_check_s": reuse,
            "estimated_80369_frames_s": total * COLD_FRAMES / len(store)}


def _version(dist):
    from importlib import metadata

    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=600)
    ap.add_argument("--quality", type=int, default=85)
    ap.add_argument("--noise", type=float, default=2.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--store-frames", type=int, default=8000)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results"
                    / "bench_tiny.json")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT / "src"))
    import PIL

    datas = make_frames(args.frames, args.quality, args.noise)
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        paths = []
        for k, data in enumerate(datas):
            p = Path(tmp) / f"{k:05d}.jpeg"
            p.write_bytes(data)
            paths.append(p)
        rows = bench_decode(paths, args.repeat)
        store = bench_store(datas, args.store_frames, tmp) if args.store_frames else None
    load_after = os.getloadavg()
    for w in (1, 2):
        peers = [v["frames_per_s"] for k, v in rows.items()
                 if k.startswith("pillow") and v["workers"] == w]
        limits = [v for k, v in rows.items() if k.startswith("limit_") and v["workers"] == w]
        limit = max(v["frames_per_s"] for v in limits)
        limit_cpu = max(v["frames_per_cpu_s"] for v in limits)
        for k in (f"tinyplaces_{w}", f"tinyplaces_pillow_decoder_{w}"):
            if k in rows:
                rows[k]["ratio_vs_pillow"] = rows[k]["frames_per_s"] / max(peers)
                rows[k]["ratio_vs_decoder_limit"] = rows[k]["frames_per_s"] / limit
                # the same per CPU-second: what a loaded machine still measures
                rows[k]["ratio_vs_decoder_limit_cpu"] = rows[k]["frames_per_cpu_s"] / limit_cpu
    t2 = rows["tinyplaces_2"]
    targets = {"2 workers >= 90% of the decoder limit": (
                   f"{100 * t2['ratio_vs_decoder_limit']:.1f}%", "90%",
                   t2["ratio_vs_decoder_limit"] >= 0.9),
               "2 workers >= 1,500 frames/s": (f"{t2['frames_per_s']:.0f}", "1500",
                                               t2["frames_per_s"] >= 1500)}
    result = {
        "benchmark": "bench_tiny", "frames": args.frames,
        "source": "places365 photos upscaled" if (SHARED / "places365-rooms").is_dir()
        else "synthetic", "quality": args.quality, "noise": args.noise,
        "mean_jpeg_bytes": float(np.mean([len(d) for d in datas])),
        "cpus": len(os.sched_getaffinity(0)), "load_average": load_before,
        "load_average_after": load_after,
        "python": platform.python_version(), "Pillow": PIL.__version__,
        "simplejpeg": _version("simplejpeg"),
        "decode": rows, "targets_met": {k: v[2] for k, v in targets.items()},
        "fast_vs_full_decode": accuracy(datas), "store": store,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1))
    print(f"{args.frames} frames 640x480, mean {result['mean_jpeg_bytes'] / 1000:.0f} KB, "
          f"load average {load_before[0]:.1f} before, {load_after[0]:.1f} after, on "
          f"{result['cpus']} cpus; limit_*: the bare reduced-scale decode of the same files")
    for k, v in rows.items():
        extra = (f"  x{v['ratio_vs_pillow']:.2f} vs best Pillow, "
                 f"{100 * v['ratio_vs_decoder_limit']:.0f}% of the decoder limit "
                 f"({100 * v['ratio_vs_decoder_limit_cpu']:.0f}% per CPU-s)"
                 if "ratio_vs_pillow" in v else "")
        print(f"  {k:<28} {v['frames_per_s']:6.0f} frames/s (median "
              f"{v['frames_per_s_median']:.0f}; {v['frames_per_cpu_s']:.0f} per CPU-s){extra}")
    for k, (value, target, ok) in targets.items():
        print(f"  target {k}: {value} (target {target}): {'met' if ok else 'NOT met'}")
    acc = result["fast_vs_full_decode"]
    print(f"  fast vs full decode: mean {acc['mean_abs_gray_levels']:.3f}, max "
          f"{acc['max_abs_gray_levels']} gray levels")
    if store:
        print(f"  tinyfy {store['frames']} frames in {store['sequences']} tars: "
              f"{store['tinyfy_s']:.1f} s ({store['frames_per_s']:.0f} frames/s, "
              f"{store['frames_per_cpu_s']:.0f} per CPU-s); "
              f"80,369 frames ~ {store['estimated_80369_frames_s']:.0f} s; up-to-date "
              f"check {store['up_to_date_check_s']:.2f} s")
    print(f"wrote {args.out}")
    return result


if __name__ == "__main__":
    main()
