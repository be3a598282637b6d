"""How fast the simulated COLD world (tinyplaces.sim) is built: per stage and as a whole.

1. Stages, in this process (one core), on frames spread over a tour of freiburg's path 1
   under each illumination, at the default world's settings (640x480 files, scene
   ray-cast at 320x240): the ray cast (``bank_index``), the camera model
   (``develop_index``) and the JPEG file (``encode_jpeg``: the 2x enlargement + encode,
   then the write), in CPU ms per frame (``time.process_time``) and wall ms; the light
   bake (once per sequence) apart. Each stage is timed with the compiled kernels and
   with their NumPy reference (``kernels=False``, Pillow's resize; the same bytes) on the
   same frames, interleaved in rounds of 10 frames; the ratio to the reference and to
   the old figures (``OLD_MS``, SIM_VERSION 2 on a quiet machine) is printed beside the
   3x target. The floor: Pillow encoding and writing the same number of ready 640x480
   frames, what any image writer pays anyway.
2. Whole worlds, from an empty folder with ``simulate(..., n_jobs)``: the quick world and
   the default world (29,012 frames), wall time and CPU time of this process and its
   workers (``resource.getrusage``), frames/s.

The load averages (``os.getloadavg``) are recorded beside every figure: on a shared
machine CPU time and the ratios between stages survive load better than wall time.
Writes JSON; asserts nothing about time.

    python benchmarks/bench_sim.py              # stages (100 frames a condition), both worlds
    python benchmarks/bench_sim.py --quick      # stages (30 frames), the quick world only
    python benchmarks/bench_sim.py --worlds none --frames 300
"""

import argparse
import io
import json
import os
import platform
import resource
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
from PIL import Image

DEFAULT_OUT = "benchmarks/results/bench_sim.json"


def _load():
    return [round(v, 2) for v in os.getloadavg()]


def _cpu(who):
    r = resource.getrusage(who)
    return r.ru_utime + r.ru_stime


OLD_MS = {"raycast": 4.1, "camera": 3.4, "jpeg_write": 3.0}
"""CPU ms per frame of the stages before the compiled kernels (SIM_VERSION 2, issue 13,
a quiet machine): about 95 frames per CPU second."""
TARGET = 3.0


def _stage_times(B, cam, poses, pick, size, rw, rh, tmp, kernels):
    from tinyplaces.sim import render as rd

    cpu, wall = np.zeros(3), np.zeros(3)
    for i in pick:
        x, y, th, om = poses[i]
        c, t = [time.process_time()], [time.perf_counter()]
        idx = rd.bank_index(B, x, y, th, rw, rh, kernels=kernels)
        c.append(time.process_time())
        t.append(time.perf_counter())
        img = cam.develop_index(B.bank, idx, om)
        c.append(time.process_time())
        t.append(time.perf_counter())
        if kernels:
            data = rd.encode_jpeg(img, size)
        else:  # Pillow's resize (what the kernel replaces, the same bytes)
            im = Image.fromarray(img).resize(tuple(size), Image.BILINEAR)
            buf = io.BytesIO()
            im.save(buf, "JPEG", quality=82)
            data = buf.getvalue()
        Path(tmp, f"{i}.jpeg").write_bytes(data)
        c.append(time.process_time())
        t.append(time.perf_counter())
        cpu += np.diff(c)
        wall += np.diff(t)
    return cpu, wall


def bench_stages(n_frames, lab="freiburg", sequence_path=1):
    """Per-stage CPU and wall ms per frame under each illumination (one process): the
    compiled kernels and, on the same frames, interleaved in rounds of 10 frames, the
    NumPy reference (``kernels=False``, Pillow's resize)."""
    from tinyplaces.sim import render as rd
    from tinyplaces.sim import world as w

    size, scale = w.DEFAULT_WORLD["image_size"], 0.5
    rw, rh = int(size[0] * scale), int(size[1] * scale)
    out = {"lab": f"sim-{lab}", "sequence_path": sequence_path, "image_size": list(size),
           "render_size": [rw, rh], "compiled": rd.compiled() is not None,
           "old_cpu_ms_per_frame": OLD_MS, "conditions": {}}
    settings = {"random_state": 0, "max_frames": None}
    for cond in ("cloudy", "night", "sunny"):
        load0 = _load()
        seq = f"seq{sequence_path}_{cond}1"
        scene, dyn, poses, *_ = w._journey(lab, seq, settings)
        c0, t0 = time.process_time(), time.perf_counter()
        baked = rd.bake(scene, scene.surfaces + dyn, cond)
        bake_cpu, bake_wall = time.process_time() - c0, time.perf_counter() - t0
        pick = np.linspace(0, len(poses) - 1, min(n_frames, len(poses))).astype(int)
        cams = {k: rd.Camera(np.random.default_rng(1), rw, rh, cond, kernels=k)
                for k in (True, False)}
        # compile (or load the compiled code) before timing
        _stage_times(baked, rd.Camera(np.random.default_rng(1), rw, rh, cond), poses,
                     pick[:1], size, rw, rh, tempfile.gettempdir(), True)
        res = {k: [np.zeros(3), np.zeros(3)] for k in (True, False)}
        with tempfile.TemporaryDirectory() as tmp:
            for start in range(0, len(pick), 10):
                for k in (True, False):
                    cpu, wall = _stage_times(baked, cams[k], poses, pick[start:start + 10],
                                             size, rw, rh, tmp, k)
                    res[k][0] += cpu
                    res[k][1] += wall
            img = cams[True].develop_index(baked.bank, rd.bank_index(baked, *poses[pick[-1]][:3],
                                                                       rw, rh))
            # the floor: Pillow encoding and writing as many ready frames of the same size
            big = Image.fromarray(img).resize(tuple(size), Image.BILINEAR)
            c0 = time.process_time()
            for i in range(len(pick)):
                big.save(Path(tmp, f"p{i}.jpeg"), quality=82)
            peer_cpu = time.process_time() - c0
        n = len(pick)
        r = {"frames": n, "bake_cpu_s": round(bake_cpu, 3), "bake_wall_s": round(bake_wall, 3)}
        for k, name in ((True, "compiled"), (False, "numpy")):
            ms, wms = 1e3 * res[k][0] / n, 1e3 * res[k][1] / n
            r[name] = {
                "cpu_ms_per_frame": {"raycast": round(ms[0], 3), "camera": round(ms[1], 3),
                                     "jpeg_write": round(ms[2], 3), "total": round(ms.sum(), 3)},
                "wall_ms_per_frame": {"raycast": round(wms[0], 3), "camera": round(wms[1], 3),
                                      "jpeg_write": round(wms[2], 3),
                                      "total": round(wms.sum(), 3)},
                "frames_per_cpu_s": round(1e3 / ms.sum(), 1)}
        r["speedup_vs_numpy"] = round(res[False][0].sum() / res[True][0].sum(), 2)
        r["speedup_vs_old"] = round(sum(OLD_MS.values()) / r["compiled"]["cpu_ms_per_frame"]
                                    ["total"], 2)
        r["pillow_encode_write_cpu_ms_per_frame"] = round(1e3 * peer_cpu / n, 3)
        r["load_before_after"] = [load0, _load()]
        out["conditions"][cond] = r
    return out


def bench_world(quick, n_jobs, max_frames=None):
    """Build a world from an empty folder; wall and CPU seconds (with the workers')."""
    from tinyplaces.sim import simulate
    from tinyplaces.sim import world as w

    tmp = tempfile.mkdtemp(prefix="bench_sim_")
    try:
        load0 = _load()
        c0 = _cpu(resource.RUSAGE_SELF) + _cpu(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        root = simulate(tmp, quick=quick, n_jobs=n_jobs, max_frames=max_frames, reuse=False)
        wall = time.perf_counter() - t0
        cpu = _cpu(resource.RUSAGE_SELF) + _cpu(resource.RUSAGE_CHILDREN) - c0
        frames = sum(s["frames"] for s in w.read_manifest(root)["summary"])
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return {"world": "quick" if quick else "default", "max_frames": max_frames,
            "n_jobs": n_jobs, "frames": frames, "wall_s": round(wall, 2),
            "cpu_s": round(cpu, 2), "frames_per_s": round(frames / wall, 1),
            "frames_per_cpu_s": round(frames / cpu, 1), "cpu_per_wall": round(cpu / wall, 2),
            "load_before_after": [load0, _load()]}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true",
                    help="30 frames a condition and the quick world only")
    ap.add_argument("--frames", type=int, default=None,
                    help="frames timed per condition (default 100; --quick 30)")
    ap.add_argument("--worlds", choices=("both", "quick", "default", "none"), default=None,
                    help="worlds built from an empty folder (default both; --quick: quick)")
    ap.add_argument("--max-frames", type=int, default=None,
                    help="truncate every sequence of the built worlds (a shorter check)")
    ap.add_argument("--n-jobs", type=int, default=None, help="worker processes (default: all CPUs)")
    ap.add_argument("--out", default=DEFAULT_OUT)
    args = ap.parse_args()
    frames = args.frames or (30 if args.quick else 100)
    worlds = args.worlds or ("quick" if args.quick else "both")
    n_jobs = args.n_jobs or os.cpu_count() or 1

    import tinyplaces
    from tinyplaces.sim import world as w

    results = {"machine": {"cpu_count": os.cpu_count(), "python": platform.python_version(),
                           "numpy": np.__version__, "platform": platform.platform()},
               "sim_version": w.SIM_VERSION, "tinyplaces": tinyplaces.__file__,
               "note": "simulated data; CPU time and the stage ratios survive load better "
                       "than wall time: see load_before_after (1, 5, 15 min)"}
    results["stages"] = bench_stages(frames)
    for cond, r in results["stages"]["conditions"].items():
        for name in ("compiled", "numpy"):
            ms = r[name]["cpu_ms_per_frame"]
            print(f"{cond:6s} {name:8s} CPU ms/frame: ray cast {ms['raycast']:.2f}, "
                  f"camera {ms['camera']:.2f}, JPEG + write {ms['jpeg_write']:.2f}, "
                  f"total {ms['total']:.2f} ({r[name]['frames_per_cpu_s']:.0f} frames per CPU s)")
        print(f"{cond:6s} compiled: {r['speedup_vs_numpy']:.2f}x the NumPy reference (same "
              f"load), {r['speedup_vs_old']:.2f}x the old figures ({sum(OLD_MS.values()):.1f} "
              f"ms, a quiet machine; target {TARGET:.0f}x); Pillow encoding + writing ready "
              f"frames {r['pillow_encode_write_cpu_ms_per_frame']:.2f} ms; bake "
              f"{r['bake_cpu_s']:.2f} CPU s; load {r['load_before_after']}")
    results["worlds"] = []
    for quick in {"both": (True, False), "quick": (True,), "default": (False,),
                  "none": ()}[worlds]:
        r = bench_world(quick, n_jobs, args.max_frames)
        results["worlds"].append(r)
        print(f"{r['world']} world ({r['frames']} frames, n_jobs {n_jobs}): "
              f"wall {r['wall_s']:.1f} s, "
              f"CPU {r['cpu_s']:.1f} s ({r['frames_per_s']:.0f} frames/s, "
              f"{r['frames_per_cpu_s']:.0f} per CPU s); load {r['load_before_after']}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
