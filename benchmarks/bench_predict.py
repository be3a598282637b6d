"""Prediction speed: 640x480 JPEG on disk -> decision (room or "unknown").

The frames are a simulated COLD sequence (``tinyplaces.sim.simulate``, 640x480 JPEG at
quality 82, like the camera's); ``--noise`` uses random noisy scenes instead, which
compress worse and decode slower.

Measures, for a PlaceRecognizer of the recommended settings (``PlaceRecognizer()``:
768-512-128, both layers' codes, softmax head, fine-tuned as it is from 1,000 training
frames, the novelty model):

- batch throughput: ``rec.predict(paths)`` on all frames at once, frames per second;
- one-at-a-time latency (what a robot sees per frame): ``rec.predict([path])`` then
  ``rec.hmm_.update(p)``, median and 99th percentile over every frame;
- the same with novelty on: ``rec.predict(paths, novelty=True)``,
  ``rec.predict([path], novelty=True)``, and the robot loop of the README (decode once,
  probabilities, novelty, filter update, decision);
- the robot loop as a camera drives it, at 30 frames/s (a sleep between frames, 300
  frames), with each engine, beside the same frames back to back in alternate rounds:
  between a camera's frames other work takes the caches, so each frame reads the
  decoder's tables and the model's weights from memory;
- what bounds one frame: its decode alone (``rec.tiny_images([path])``, libjpeg-turbo's
  reduced-scale decode), and one frame with novelty on when the products may use every
  BLAS thread (``tinyplaces._threads.FEW_FRAMES = 0``; by default the products of a few
  frames run on one thread, see ``tinyplaces/_threads.py``), in alternate rounds with
  the default so that both see the same machine;

side by side with the peer a user would write without tinyplaces: PIL full decode,
``convert("L").resize((32, 24), BILINEAR)``, then the same whitening, DBN and softmax;
and, where onnxruntime is installed, the model alone (tiny image -> probabilities, and
with the novelty model) in tinyplaces against the same model exported by ``tinyplaces
export`` and run by ONNX Runtime (what a robot without tinyplaces runs). Prints ratios
and writes JSON; asserts nothing about time.

    python benchmarks/bench_predict.py [--frames 1000] [--out benchmarks/results/predict.json]
"""

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
from PIL import Image


def make_jpegs(folder, n, rng):
    """``n`` 640x480 JPEGs of smooth random scenes (4 'rooms' of different layout)."""
    paths, labels = [], []
    base = [rng.random((6, 8)) for _ in range(4)]
    for i in range(n):
        room = i % 4
        small = np.clip(base[room] + 0.15 * rng.standard_normal((6, 8)), 0, 1)
        img = Image.fromarray((small * 255).astype(np.uint8)).resize((640, 480),
                                                                     Image.BICUBIC)
        arr = np.asarray(img, dtype=np.float32) + 12 * rng.standard_normal((480, 640))
        rgb = np.repeat(np.clip(arr, 0, 255).astype(np.uint8)[..., None], 3, axis=2)
        p = Path(folder) / f"frame{i:05d}.jpeg"
        Image.fromarray(rgb).save(p, quality=90)
        paths.append(str(p))
        labels.append(f"R{room}")
    return paths, np.array(labels)


def sim_jpegs(folder, n):
    """``n`` frames of simulated COLD runs (640x480 JPEG), with their rooms."""
    from tinyplaces.datasets import load_cold
    from tinyplaces.sim import simulate

    root = simulate(Path(folder) / "world", labs=["saarbruecken"],
                    sequences=["seq1_cloudy1", "seq1_night1"], image_size=(640, 480))
    idx = load_cold(root)
    rows = np.linspace(0, len(idx) - 1, n).round().astype(int)
    return [str(s) for s in idx["source"][rows]], np.asarray(idx["category"])[rows]


def peer_tiny(path):
    with Image.open(path) as im:
        return np.asarray(im.convert("L").resize((32, 24), Image.BILINEAR),
                          dtype=np.float32).reshape(1, -1) / 255.0


def percentiles(times):
    t = np.asarray(times) * 1e3
    return {"median_ms": float(np.median(t)), "p99_ms": float(np.percentile(t, 99)),
            "mean_ms": float(t.mean())}


def onnx_latency(rec, paths):
    """One tiny image -> probabilities, then -> probabilities and novelty:
    ``rec.predict_proba`` against the model exported without its novelty model, and
    ``rec.proba_and_novelty`` against the whole exported graph, in ONNX Runtime (each
    in its own loop over the frames, two alternate rounds; each as configured by default).
    None without onnxruntime."""
    try:
        import onnxruntime as ort

        from tinyplaces.export import to_onnx
    except ImportError:
        return None
    tiny = rec.pipeline_.named_steps["tiny"].transform(paths).reshape(len(paths), 768)

    def session(novelty):
        return ort.InferenceSession(to_onnx(rec, novelty=novelty).SerializeToString(),
                                    providers=["CPUExecutionProvider"])

    plain, whole = session(False), session(True)
    times = {"proba": ([], []), "novelty": ([], [])}
    # one loop per implementation, as a robot runs one: two sessions in turn each wait
    # on the other's spinning thread pool (measured: the whole graph's p99 0.47 ms alone,
    # 4.4 ms so), and tinyplaces between two runs of a session evicts its weights (its
    # median 0.25-0.27 ms alone against 0.31-0.34 ms so); two alternate rounds each
    for key, ours, sess in (("proba", rec.predict_proba, plain),
                            ("novelty", rec.proba_and_novelty, whole)):
        for _ in range(2):
            for k, run in enumerate((ours, lambda x, s=sess: s.run(None, {"tiny": x}))):
                for x in tiny[:, None, :]:
                    t0 = time.perf_counter()
                    run(x)
                    times[key][k].append(time.perf_counter() - t0)
    P, score, novel = whole.run(None, {"tiny": tiny})
    ref_P, ref_novel = rec.proba_and_novelty(tiny)
    ref_score = rec.novelty_score(tiny)
    return {"tinyplaces": percentiles(times["proba"][0]),
            "onnxruntime": percentiles(times["proba"][1]),
            "with_novelty": {"tinyplaces": percentiles(times["novelty"][0]),
                             "onnxruntime": percentiles(times["novelty"][1]),
                             "max_abs_score_difference": float(np.abs(score - ref_score).max()),
                             "novel_disagreements": int((novel != ref_novel).sum())},
            "onnxruntime_version": ort.__version__,
            "max_abs_difference": float(np.abs(P - ref_P).max())}


def robot_loop(rec, paths):
    """The node's step, ``OnlineRecognizer.step`` on a frame's JPEG bytes (decode, the
    model with novelty, the HMM filter, the decision), with each engine: tinyplaces,
    and the model's ONNX graph in ONNX Runtime where it is installed. Two alternate
    rounds of each over every frame; percentiles per engine."""
    from tinyplaces.exceptions import InputError
    from tinyplaces.recognition import OnlineRecognizer

    frames = [Path(p).read_bytes() for p in paths]
    engines = {"tinyplaces": OnlineRecognizer(rec)}
    try:
        engines["onnxruntime"] = OnlineRecognizer(rec, engine="onnxruntime")
    except InputError:
        pass                                              # no onnx / onnxruntime
    times = {k: [] for k in engines}
    for _ in range(2):
        for k, online in engines.items():
            online.reset()
            for i, f in enumerate(frames):
                t0 = time.perf_counter()
                online.step(f, stamp=0.1 * i)
                times[k].append(time.perf_counter() - t0)
    return {k: percentiles(v) for k, v in times.items()}


def paced_loop(rec, paths, rate=30.0, n=300):
    """The robot loop as a camera drives it: ``OnlineRecognizer.step`` on ``n`` frames
    ``1 / rate`` s apart (sleeping between them), with each engine, and tinyplaces on
    the same frames back to back, in alternate rounds. Between a camera's frames other
    work (the host's other tenants, on a robot its other nodes) takes the caches the
    decoder and the model's weights were in, and the core may idle: each frame then
    reads them from memory."""
    from tinyplaces.exceptions import InputError
    from tinyplaces.recognition import OnlineRecognizer

    frames = [Path(p).read_bytes() for p in paths[:n]]
    runs = {"paced": (OnlineRecognizer(rec), 1 / rate),
            "back_to_back": (OnlineRecognizer(rec), 0.0)}
    try:
        runs["paced_onnxruntime"] = (OnlineRecognizer(rec, engine="onnxruntime"), 1 / rate)
    except InputError:
        pass                                              # no onnx / onnxruntime
    times = {k: [] for k in runs}
    for _ in range(2):
        for kind, (online, gap) in runs.items():
            online.reset()
            for i, f in enumerate(frames):
                if gap:
                    time.sleep(gap)
                t0 = time.perf_counter()
                online.step(f, stamp=i / rate)
                times[kind].append(time.perf_counter() - t0)
    return {"rate_per_s": rate, **{k: percentiles(v) for k, v in times.items()}}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--out", default="benchmarks/results/predict.json")
    ap.add_argument("--noise", action="store_true", help="noisy random scenes, not sim")
    args = ap.parse_args()

    from tinyplaces import PlaceRecognizer, _threads
    from tinyplaces.recognition import decide

    saved_few = _threads.FEW_FRAMES

    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as tmp:
        if args.noise:
            paths, labels = make_jpegs(tmp, args.frames, rng)
        else:
            paths, labels = sim_jpegs(tmp, args.frames)
        # training epochs do not change prediction cost; the architecture does. A default
        # recognizer trained on 1,000 frames or more is fine-tuned (fine_tune="auto"), and
        # then the novelty model's DBN is no longer the classifier's: frames are coded
        # twice with novelty on. Fine-tuned here (one epoch) so that the path is that one.
        rec = PlaceRecognizer(n_iter=1, fine_tune=True, fine_tune_params={"max_epochs": 1},
                              random_state=0).fit(paths[:400], labels[:400])
        rec.predict(paths[:20])  # warm-up (imports, caches)

        t0 = time.perf_counter()
        decisions = rec.predict(paths)
        batch_s = time.perf_counter() - t0

        one, one_hmm = [], []
        rec.hmm_.reset()
        for p in paths:
            t0 = time.perf_counter()
            rec.predict([p])
            one.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            rec.hmm_.update(rec.predict_proba([p])[0])
            one_hmm.append(time.perf_counter() - t0)

        # the peer: PIL full decode + bilinear resize, then the same model
        model = rec.pipeline_[1:]
        t0 = time.perf_counter()
        X = np.concatenate([peer_tiny(p) for p in paths])
        model.predict_proba(X)
        peer_batch_s = time.perf_counter() - t0
        peer_one = []
        for p in paths:
            t0 = time.perf_counter()
            model.predict_proba(peer_tiny(p))
            peer_one.append(time.perf_counter() - t0)

        # novelty on: batch, one frame, and the README's online loop
        t0 = time.perf_counter()
        novel_decisions = rec.predict(paths, novelty=True)
        novelty_batch_s = time.perf_counter() - t0
        one_nov, loop_nov, all_threads, decode = [], [], [], []
        for rnd in range(4):   # alternate rounds: one BLAS thread (default) / every thread
            _threads.FEW_FRAMES = saved_few if rnd % 2 == 0 else 0
            for p in paths:
                t0 = time.perf_counter()
                rec.predict([p], novelty=True)
                (one_nov if rnd % 2 == 0 else all_threads).append(time.perf_counter() - t0)
        _threads.FEW_FRAMES = saved_few
        for p in paths:
            t0 = time.perf_counter()
            rec.tiny_images([p])
            decode.append(time.perf_counter() - t0)
        rec.hmm_.reset()
        for p in paths:
            t0 = time.perf_counter()
            tiny = rec.tiny_images([p])
            P, novel = rec.proba_and_novelty(tiny)
            novel = novel[0]
            posterior = rec.hmm_.update(P[0], novel=novel)
            "novel" if novel else decide(posterior[None], rec.classes_)[0]
            loop_nov.append(time.perf_counter() - t0)

        onnx = onnx_latency(rec, paths)
        robot = robot_loop(rec, paths)
        paced = paced_loop(rec, paths)

    n = len(paths)
    res = {
        "benchmark": "predict: 640x480 JPEG -> decision",
        "frames": n,
        "images": "noisy random scenes" if args.noise else "simulated COLD frames",
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                    "note": "shared machine, other jobs running: figures are noisy"},
        "tinyplaces": {"batch_frames_per_s": n / batch_s,
                       "one_at_a_time": percentiles(one),
                       "one_at_a_time_with_hmm_update": percentiles(one_hmm),
                       "decode_only": percentiles(decode),
                       "novelty": {"batch_frames_per_s": n / novelty_batch_s,
                                   "one_at_a_time": percentiles(one_nov),
                                   "online_loop_with_hmm": percentiles(loop_nov),
                                   "one_at_a_time_every_blas_thread":
                                       percentiles(all_threads),
                                   "novel_fraction": float(np.mean(
                                       novel_decisions == rec.novelty_label))}},
        "peer_pil_resize": {"batch_frames_per_s": n / peer_batch_s,
                            "one_at_a_time": percentiles(peer_one)},
        "accepted_fraction": float(np.mean(decisions != rec.unknown_label)),
    }
    res["ratios"] = {
        "batch_speedup_vs_peer": res["tinyplaces"]["batch_frames_per_s"]
        / res["peer_pil_resize"]["batch_frames_per_s"],
        "latency_p99_peer_over_ours": res["peer_pil_resize"]["one_at_a_time"]["p99_ms"]
        / res["tinyplaces"]["one_at_a_time"]["p99_ms"],
    }
    if onnx is not None:
        res["model_only_tiny_to_probabilities"] = onnx
    res["robot_loop_online_step"] = robot
    res["robot_loop_at_camera_rate"] = paced
    t = res["tinyplaces"]
    print(f"batch: {t['batch_frames_per_s']:.0f} frames/s "
          f"(peer PIL resize {res['peer_pil_resize']['batch_frames_per_s']:.0f}; "
          f"x{res['ratios']['batch_speedup_vs_peer']:.2f})")
    print(f"one at a time: median {t['one_at_a_time']['median_ms']:.3f} ms, p99 "
          f"{t['one_at_a_time']['p99_ms']:.3f} ms (peer p99 "
          f"{res['peer_pil_resize']['one_at_a_time']['p99_ms']:.3f} ms)")
    print(f"with HMM update: p99 {t['one_at_a_time_with_hmm_update']['p99_ms']:.3f} ms")
    nv = t["novelty"]
    print(f"novelty on: batch {nv['batch_frames_per_s']:.0f} frames/s; one at a time median "
          f"{nv['one_at_a_time']['median_ms']:.3f} ms, p99 {nv['one_at_a_time']['p99_ms']:.3f}"
          f" ms; online loop with the filter p99 {nv['online_loop_with_hmm']['p99_ms']:.3f} ms"
          f" ({100 * nv['novel_fraction']:.1f}% of these frames novel)")
    ev, dc = nv["one_at_a_time_every_blas_thread"], t["decode_only"]
    print(f"  the same, every BLAS thread: median {ev['median_ms']:.3f} ms, p99 "
          f"{ev['p99_ms']:.3f} ms; the decode alone: median {dc['median_ms']:.3f} ms, p99 "
          f"{dc['p99_ms']:.3f} ms")
    print(f"  target one frame p99 < 2 ms with novelty on: {nv['one_at_a_time']['p99_ms']:.2f}"
          f" ms ({'met' if nv['one_at_a_time']['p99_ms'] < 2 else 'NOT met'}); batch >= "
          f"1,000 frames/s: {nv['batch_frames_per_s']:.0f} "
          f"({'met' if nv['batch_frames_per_s'] >= 1000 else 'NOT met'})")
    if onnx is not None:
        o = onnx
        print(f"model alone, one tiny image: tinyplaces median {o['tinyplaces']['median_ms']:.3f}"
              f" ms, p99 {o['tinyplaces']['p99_ms']:.3f} ms; ONNX Runtime median "
              f"{o['onnxruntime']['median_ms']:.3f} ms, p99 {o['onnxruntime']['p99_ms']:.3f} ms"
              f" (max |dp| {o['max_abs_difference']:.1e})")
        w = o["with_novelty"]
        print(f"  with novelty: tinyplaces median {w['tinyplaces']['median_ms']:.3f} ms, p99 "
              f"{w['tinyplaces']['p99_ms']:.3f} ms; ONNX Runtime median "
              f"{w['onnxruntime']['median_ms']:.3f} ms, p99 {w['onnxruntime']['p99_ms']:.3f} ms"
              f" (max |dscore| {w['max_abs_score_difference']:.1e}, "
              f"{w['novel_disagreements']} novel decisions differ)")
    for k, r in robot.items():
        print(f"robot loop, OnlineRecognizer.step on JPEG bytes (decode, novelty, filter), "
              f"engine {k}: median {r['median_ms']:.3f} ms, p99 {r['p99_ms']:.3f} ms "
              f"(target p99 < 2 ms: {'met' if r['p99_ms'] < 2 else 'NOT met'})")
    pc, bb = paced["paced"], paced["back_to_back"]
    po = paced.get("paced_onnxruntime")
    print(f"robot loop at {paced['rate_per_s']:.0f} frames/s (a sleep between frames), engine "
          f"tinyplaces: median {pc['median_ms']:.3f} ms, p99 {pc['p99_ms']:.3f} ms"
          + ("" if po is None else f"; onnxruntime: median {po['median_ms']:.3f} ms, p99 "
             f"{po['p99_ms']:.3f} ms")
          + f"; tinyplaces on the same frames back to back: median {bb['median_ms']:.3f} ms, "
          f"p99 {bb['p99_ms']:.3f} ms")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=1) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
