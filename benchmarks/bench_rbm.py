"""CD-1 epoch time of a 768 -> 256 RBM on 20,000 float32 rows at batch 100.

Side by side, in one run: tinyplaces (NumPy backend), tinyplaces (torch backend on the
CPU, with float32 products and with ``training_precision="bfloat16"``: bfloat16 products,
float32 everything else), scikit-learn's BernoulliRBM with the same data, batch and
learning rate, and the bare time of the five float32 GEMMs one epoch needs (the limit: 3
forward products and the two gradient products, here at batch 100), with NumPy's BLAS
(the target's reference) and with torch's. Each figure is the best of ``--repeats``
interleaved rounds of ``--epochs`` epochs, since this machine is shared and noisy.
Prints seconds per epoch and each ratio beside its target, with the load average, and
writes them as JSON. Asserts nothing.

"Bare products" are the matrix products of an epoch and nothing else: the same flops as
the CD-1 step's (tinyplaces does the two gradient products as one product of the
stacked batch, scikit-learn as two), without the sigmoid, the sampling, the shuffle and
the updates. The best ratio a float32 implementation could reach over scikit-learn is
scikit-learn / (the faster bare products): printed as the bound of the 3x target in
float32 (the bfloat16 row is not bound by it: its products are others, and cheaper).

``--threads N`` caps every BLAS and torch's intra-op pool at N threads (default 1: the
machine is shared; on a quiet machine ``--threads 2`` measures both cores; never set it
above the free cores: oversubscribed OpenMP threads spin and run 10x slower).

``--profile`` adds one torch-backend epoch under torch's profiler: self CPU per op.

    python benchmarks/bench_rbm.py [--rows 20000] [--epochs 3] [--repeats 3]
                                   [--threads 1] [--profile] [--out F]
"""

import argparse
import json
import os
import platform
import time
import warnings
from pathlib import Path

import numpy as np


def bare_gemms(X, n_hidden, batch_size):
    """One epoch of just the five GEMMs, into preallocated outputs."""
    n, n_vis = X.shape
    W = np.full((n_hidden, n_vis), 0.01, dtype=X.dtype)
    h = np.empty((batch_size, n_hidden), dtype=X.dtype)
    v = np.empty((batch_size, n_vis), dtype=X.dtype)
    g = np.empty((n_hidden, n_vis), dtype=X.dtype)
    t0 = time.perf_counter()
    for start in range(0, n - batch_size + 1, batch_size):
        xb = X[start:start + batch_size]
        np.matmul(xb, W.T, out=h)          # positive hidden input
        np.matmul(h, W, out=v)             # reconstruction
        np.matmul(v, W.T, out=h)           # negative hidden input
        np.matmul(h.T, xb, out=g)          # positive statistics
        np.matmul(h.T, v, out=g)           # negative statistics
    return time.perf_counter() - t0


def bare_gemms_torch(X, n_hidden, batch_size):
    """The same five GEMMs with torch on the CPU (its own BLAS)."""
    import torch

    Xt = torch.from_numpy(X)
    n, n_vis = X.shape
    W = torch.full((n_hidden, n_vis), 0.01)
    h = torch.empty((batch_size, n_hidden))
    v = torch.empty((batch_size, n_vis))
    g = torch.empty((n_hidden, n_vis))
    t0 = time.perf_counter()
    for start in range(0, n - batch_size + 1, batch_size):
        xb = Xt[start:start + batch_size]
        torch.matmul(xb, W.T, out=h)
        torch.matmul(h, W, out=v)
        torch.matmul(v, W.T, out=h)
        torch.matmul(h.T, xb, out=g)
        torch.matmul(h.T, v, out=g)
    return time.perf_counter() - t0


def profile_torch_epoch(X, make_rbm, top=14):
    """Self CPU time per torch op of one epoch of the torch backend (torch's profiler),
    with the epoch's wall time: how much of it the products take, and what the rest
    is. ``(wall s, self CPU ms of all ops, [(op, self CPU ms, calls), ...])``, largest
    first."""
    from torch.profiler import ProfilerActivity, profile

    make_rbm(1).fit(X[:1000])                       # warm-up
    rbm = make_rbm(1)
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        t0 = time.perf_counter()
        rbm.fit(X)
        wall = time.perf_counter() - t0
    ops = sorted(prof.key_averages(), key=lambda e: -e.self_cpu_time_total)
    total = sum(e.self_cpu_time_total for e in ops) / 1000
    return wall, total, [(e.key, e.self_cpu_time_total / 1000, e.count) for e in ops[:top]]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=20000)
    ap.add_argument("--epochs", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--profile", action="store_true",
                    help="also print where one torch-backend epoch spends its time, per op")
    ap.add_argument("--out", default="benchmarks/results/bench_rbm.json")
    args = ap.parse_args(argv)

    from sklearn.neural_network import BernoulliRBM as SkRBM
    from threadpoolctl import threadpool_info, threadpool_limits

    threadpool_limits(args.threads)

    from tinyplaces import GaussianBernoulliRBM
    from tinyplaces.rbm._backend import cpu_bfloat16_products

    rng = np.random.default_rng(0)
    X = rng.standard_normal((args.rows, 768)).astype(np.float32)
    E = args.epochs
    lr, bs, n_hid = 0.002, 100, 256

    def ours(backend, precision="float32"):
        def run():
            rbm = GaussianBernoulliRBM(n_hid, learning_rate=lr, batch_size=bs, n_iter=E,
                                       validation_fraction=0, backend=backend,
                                       training_precision=precision, random_state=0)
            t0 = time.perf_counter()
            rbm.fit(X)
            return (time.perf_counter() - t0) / E
        return run

    def sklearn_rbm():
        rbm = SkRBM(n_components=n_hid, learning_rate=lr, batch_size=bs, n_iter=E,
                    random_state=0)
        t0 = time.perf_counter()
        rbm.fit(X)
        return (time.perf_counter() - t0) / E

    runs = {"bare_gemm": lambda: bare_gemms(X, n_hid, bs),
            "tinyplaces_numpy": ours("numpy"),
            "sklearn_bernoulli_rbm": sklearn_rbm}
    try:
        import torch

        torch.set_num_threads(args.threads)
        runs["tinyplaces_torch_cpu"] = ours("torch")
        runs["tinyplaces_torch_cpu_bf16"] = ours("torch", "bfloat16")
        bf16_native = cpu_bfloat16_products(torch)
        # the backend's warning of emulated products is printed as the result's line
        warnings.filterwarnings("ignore", message="training_precision='bfloat16' on a CPU")
        runs["bare_gemm_torch"] = lambda: bare_gemms_torch(X, n_hid, bs)
        torch_version = torch.__version__
        torch_threads = torch.get_num_threads()
        ours("torch")()                      # warm-up: torch's first call pays its start
    except ImportError:
        torch_version = torch_threads = bf16_native = None
    # interleaved rounds, best of each: the machine's speed drifts, and a drift then
    # touches every contender alike rather than whichever ran during it
    load_before = os.getloadavg()
    times = {k: [] for k in runs}
    for _ in range(args.repeats):
        for k, fn in runs.items():
            times[k].append(fn())
    results = {k: min(v) for k, v in times.items()}

    load = [round(x, 2) for x in load_before + os.getloadavg()]
    # the float32 targets are judged on float32 backends (the bfloat16 row multiplies
    # other, cheaper numbers; its own ratios are printed beside them)
    ours_keys = [k for k in results if k.startswith("tinyplaces") and not k.endswith("_bf16")]
    fastest = min(ours_keys, key=results.get)
    bare_best = min(v for k, v in results.items() if k.startswith("bare"))
    ratios = {
        "fastest_tinyplaces": fastest,
        "fastest_over_bare_gemm": results[fastest] / results["bare_gemm"],
        "sklearn_over_fastest": results["sklearn_bernoulli_rbm"] / results[fastest],
        "sklearn_over_numpy": results["sklearn_bernoulli_rbm"] / results["tinyplaces_numpy"],
        "numpy_over_bare_gemm": results["tinyplaces_numpy"] / results["bare_gemm"],
        "sklearn_over_bare_products_bound": results["sklearn_bernoulli_rbm"] / bare_best,
    }
    if "bare_gemm_torch" in results:
        ratios["torch_over_bare_gemm_torch"] = (results["tinyplaces_torch_cpu"]
                                                / results["bare_gemm_torch"])
        ratios["sklearn_over_torch_bf16"] = (results["sklearn_bernoulli_rbm"]
                                             / results["tinyplaces_torch_cpu_bf16"])
        ratios["torch_over_torch_bf16"] = (results["tinyplaces_torch_cpu"]
                                           / results["tinyplaces_torch_cpu_bf16"])
    targets = {"fastest within 1.3x of bare GEMM": ratios["fastest_over_bare_gemm"] <= 1.3,
               "fastest >= 3x faster than scikit-learn": ratios["sklearn_over_fastest"] >= 3,
               "numpy >= 2x faster than scikit-learn": ratios["sklearn_over_numpy"] >= 2}
    print(f"CD-1, 768 -> {n_hid}, {args.rows} float32 rows, batch {bs}, {args.threads} "
          f"thread(s): seconds per epoch (best of {args.repeats} x {E} epochs); load "
          f"average {load[0]:.1f} before, {load[3]:.1f} after")
    for k, v in results.items():
        print(f"  {k:24s} {v:7.3f} s   ({v / results['bare_gemm']:.2f}x bare NumPy GEMM)")
    print(f"  fastest float32 tinyplaces: {fastest}")
    for (name, ok), (value, target) in zip(targets.items(), [
            (f"{ratios['fastest_over_bare_gemm']:.2f}x", "<= 1.3x"),
            (f"{ratios['sklearn_over_fastest']:.2f}x", ">= 3x"),
            (f"{ratios['sklearn_over_numpy']:.2f}x", ">= 2x")], strict=True):
        print(f"  {name:40s} {value:>6s} (target {target}): {'met' if ok else 'NOT met'}")
    if "bare_gemm_torch" in results:
        print(f"  torch backend / its own bare products    "
              f"{ratios['torch_over_bare_gemm_torch']:5.2f}x")
    bound = ratios["sklearn_over_bare_products_bound"]
    print(f"  bound of the 3x target in float32: scikit-learn / the faster bare products "
          f"{bound:.2f}x (no float32 CD-1 epoch beats scikit-learn by more)")
    if "tinyplaces_torch_cpu_bf16" in results:
        bf = ratios["sklearn_over_torch_bf16"]
        native = {True: "in hardware", False: "emulated: no AVX512-BF16 or AMX-BF16",
                  None: "unknown whether in hardware"}[bf16_native]
        print(f"  torch, bfloat16 products ({native}): {bf:.2f}x faster than scikit-learn "
              f"(the 3x target with bfloat16 products: {'met' if bf >= 3 else 'NOT met'}), "
              f"{ratios['torch_over_torch_bf16']:.2f}x float32 torch")
    profile_rows = None
    if args.profile and torch_version is not None:
        def make(e):
            return GaussianBernoulliRBM(n_hid, learning_rate=lr, batch_size=bs, n_iter=e,
                                        validation_fraction=0, backend="torch",
                                        random_state=0)

        wall, profile_ops_total, profile_rows = profile_torch_epoch(X, make)
        print(f"  one torch epoch under the profiler: {wall:.3f} s wall (the profiler adds "
              "a few us an op); self CPU per op:")
        for name, ms, calls in profile_rows:
            print(f"    {name:28s} {ms:8.1f} ms  {100 * ms / 1000 / wall:5.1f}%  "
                  f"{calls:6d} calls")
        rest = 1 - profile_ops_total / 1000 / wall
        print(f"    outside torch ops (NumPy's uniforms, Python, the epoch's monitoring) "
              f"{100 * rest:.1f}%")
    blas = [{"lib": i.get("internal_api"), "threads": i.get("num_threads"),
             "arch": i.get("architecture")} for i in threadpool_info()]
    out = {"seconds_per_epoch": results, "ratios": ratios, "targets_met": targets,
           "torch_profile_ms_calls": profile_rows,
           "config": {"rows": args.rows, "features": 768, "hidden": n_hid, "batch": bs,
                      "learning_rate": lr, "epochs": E, "repeats": args.repeats,
                      "threads": args.threads},
           "load_average_before_after": load,
           "machine": {"python": platform.python_version(), "cpu": platform.processor(),
                       "numpy": np.__version__, "torch": torch_version,
                       "torch_threads": torch_threads, "blas": blas,
                       "bfloat16_products_in_hardware": bf16_native}}
    path = Path(args.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
