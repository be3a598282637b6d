"""The live node at camera rate: per-frame latency and frames dropped at 30 frames/s.

Starts a roscore of its own on a free port of 127.0.0.1, a ``tinyplaces node`` with a
recognizer of the recommended settings (``PlaceRecognizer()``'s 768-512-128 with both
layers' codes and the novelty model; trained for 2 epochs only, fine-tuned for one, as
the default fine-tunes a model of 1,000 training frames or more: the latency does not
depend on how long it was trained), and ``benchmarks/ros_drive.py``,
which plays the frames of a simulated 640x480 run (JPEG, quality 82, as the camera's) at
30 frames/s, as ``sensor_msgs/CompressedImage`` and then decoded as ``sensor_msgs/Image``
rgb8. Reports, for each:

- the node's own latency, callback to published (median, p99), its service time (the
  same less the wait behind the frame before), and the frames it dropped (replaced in its
  queue of one before it could take them: two frames came while one was processed);
- the end-to-end latency the camera side sees, publish to the posterior received, and
  how late the camera side sent its frames (behind the 30/s schedule: on a loaded
  machine it sends some in bursts, which the node's queue of one then drops);
- whether the decisions equal ``PlaceRecognizer.predict(frames, temporal=True,
  novelty=True)`` on the frames the node processed (all of them when none was
  dropped): the JPEG frames of the bag, or for ``Image`` the arrays the driver decoded
  them to (a full decode, whose tiny images may differ by a gray level from the JPEG
  fast path's).

Writes JSON; asserts nothing about time. Needs ROS 1 (Debian's python3-rospy,
python3-sensor-msgs, ros-core) and rosbags.

    python benchmarks/bench_node.py [--frames 600] [--rate 30] [--out benchmarks/results/node.json]
"""

import argparse
import io
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ros_drive import ROOT, roscore, stop  # noqa: E402


def world(folder, frames):
    """A simulated run of ``frames`` 640x480 frames as a ROS 1 bag, and a model."""
    from tinyplaces import PlaceRecognizer, save
    from tinyplaces.datasets import load_cold
    from tinyplaces.sim import simulate
    from tinyplaces.sim.bags import write_sequence_bag

    root = simulate(Path(folder) / "world", labs=["saarbruecken"],
                    sequences=["seq1_cloudy1"], image_size=(640, 480), max_frames=frames)
    bag = write_sequence_bag(root / "sim-saarbruecken" / "seq1_cloudy1",
                             Path(folder) / "run.bag", "ros1")
    train = simulate(Path(folder) / "train", labs=["saarbruecken"],
                     sequences=["seq1_cloudy2"], image_size=(160, 120))
    idx = load_cold(train)
    model = PlaceRecognizer(n_iter=2, fine_tune=True, fine_tune_params={"max_epochs": 1},
                            random_state=0).fit(idx, idx["category"])
    save(model, Path(folder) / "model.safetensors")
    return model, Path(folder) / "model.safetensors", bag


def percentiles(ms):
    ms = np.asarray([m for m in ms if m is not None], dtype=float)
    return {"median_ms": float(np.median(ms)), "p99_ms": float(np.percentile(ms, 99)),
            "max_ms": float(ms.max())} if ms.size else None


def run_once(env, model, model_path, bag, folder, rate, raw):
    name = "raw" if raw else "compressed"
    stats_path = Path(folder) / f"stats_{name}.json"
    topic = "/camera/image_raw" if raw else "/camera/image_raw/compressed"
    node = subprocess.Popen([sys.executable, "-m", "tinyplaces.cli", "node", str(model_path),
                             "--topic", topic, "--stats", str(stats_path)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            start_new_session=True)
    out = Path(folder) / f"drive_{name}.json"
    try:
        cmd = [sys.executable, str(Path(__file__).parent / "ros_drive.py"), "--bag", str(bag),
               "--topic", topic, "--rate", str(rate), "--timeout", "300", "--out", str(out)]
        subprocess.run(cmd + (["--raw"] if raw else []), env=env, check=True, timeout=400)
    finally:
        stop(node)
        log = node.stdout.read().decode(errors="replace")
    drive = json.loads(out.read_text())
    stats = json.loads(stats_path.read_text())
    from tinyplaces.datasets import load_rosbag

    idx = load_rosbag(bag)
    answered = np.asarray([i for i, row in enumerate(drive["frames"])
                           if row["decision"] is not None], dtype=np.intp)
    if raw:  # the node saw the frames the driver decoded (in full), not the JPEG files
        from PIL import Image

        from tinyplaces.datasets import read_frame_bytes

        frames = [np.asarray(Image.open(io.BytesIO(read_frame_bytes(s, m))).convert("RGB"))
                  for s, m in zip(idx["source"][answered], idx["member"][answered],
                                  strict=True)]
        want = model.predict(frames, temporal=True, novelty=True)
    else:
        want = model.predict(idx[answered], temporal=True, novelty=True)
    got = [drive["frames"][i]["decision"] for i in answered]
    return {
        "message": "sensor_msgs/Image rgb8" if raw else "sensor_msgs/CompressedImage JPEG",
        "rate_hz": rate, "sent": drive["sent"], "answered": drive["answered"],
        "node": stats,
        "end_to_end": percentiles([row["latency_ms"] for row in drive["frames"]]),
        "camera_late": percentiles([row["late_ms"] for row in drive["frames"]]),
        "decisions_equal_offline_on_processed_frames": got == want.tolist(),
        "node_log_tail": log.strip().splitlines()[-2:],
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=600)
    ap.add_argument("--rate", type=float, default=30.0)
    ap.add_argument("--out", default="benchmarks/results/node.json")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        t0 = time.perf_counter()
        model, model_path, bag = world(folder, args.frames)
        setup = time.perf_counter() - t0
        home = Path(folder) / "ros"
        home.mkdir()
        with roscore(home) as env:
            results = [run_once(env, model, model_path, bag, folder, args.rate, raw)
                       for raw in (False, True)]
    report = {"machine": {"python": platform.python_version(), "cpus": os.cpu_count(),
                          "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS")},
              "frames": args.frames, "image_size": [640, 480], "setup_s": setup,
              "runs": results}
    for r in results:
        n, e = r["node"], r["end_to_end"]
        print(f"{r['message']} at {r['rate_hz']:g}/s: {r['sent']} sent, {n['processed']} "
              f"processed, {n['dropped']} dropped by the node, {r['sent'] - r['answered']} "
              f"unanswered; node latency median {n['latency_median_ms']:.2f} ms, p99 "
              f"{n['latency_p99_ms']:.2f} ms (service p99 {n['service_p99_ms']:.2f} ms, max "
              f"{n['service_max_ms']:.2f} ms); end to end median {e['median_ms']:.2f} ms, "
              f"p99 {e['p99_ms']:.2f} ms; the camera side sent late by up to "
              f"{r['camera_late']['max_ms']:.1f} ms (p99 {r['camera_late']['p99_ms']:.1f}); "
              f"decisions = offline: "
              f"{r['decisions_equal_offline_on_processed_frames']}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(report, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    os.chdir(ROOT)
    main()
