"""bfloat16 training products against float32 on the development world (issue 13, item 2).

    python benchmarks/study_precision.py [--data dev|photos] [--seeds 0 1]

Runs the paper's protocol (``recognizer.PAPER``) and the recommended rows
(``protocol.settings_rows`` with ``recognizer.RECOMMENDED``: recommended, fine-tuned and
pixels) with the torch backend on one thread, the DBN trained once with float32 and once
with bfloat16 products (``training_precision``), per DBN seed, and prints one JSON line per
run: the means over the cells, the first layer's median filter spread, the alphabet's
training time and the load average. ``dev``: the simulated world of seed 1 (never the
default world); ``photos``: the Places365 train/eval split. Run it alone on the machine
(the times are wall times).
"""

import argparse
import copy
import json
import os
import time


def with_precision(settings, precision):
    """``settings`` with its DBN trained at ``precision``."""
    settings = copy.deepcopy(settings)
    dbn = settings.get("dbn_params") or {}
    settings["dbn_params"] = {**dbn, "training_precision": precision}
    return settings


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", choices=["dev", "photos"], default="dev")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    args = ap.parse_args()
    import torch
    from study_finetune import load
    from threadpoolctl import threadpool_limits

    from tinyplaces.experiments.protocol import run_protocol, settings_rows
    from tinyplaces.recognition.recognizer import PAPER, RECOMMENDED

    torch.set_num_threads(1)
    threadpool_limits(1)
    tiny, labels, cells, seq, temporal = load(args.data, False)
    for seed in args.seeds:
        for precision in ("float32", "bfloat16"):
            t0 = time.perf_counter()
            paper, _ = run_protocol(tiny, labels, cells, sequence_ids=seq, temporal=temporal,
                                    backend="torch", random_state=seed,
                                    **{k: v for k, v in with_precision(PAPER, precision).items()
                                       if k != "augment"})   # run_protocol's own
            t_paper = time.perf_counter() - t0
            rows, _ = settings_rows(tiny, labels, cells, with_precision(RECOMMENDED, precision),
                                    sequence_ids=seq, paper=paper, backend="torch",
                                    random_state=seed)
            summary = rows["summary"]
            print(json.dumps({
                "data": args.data, "seed": seed, "precision": precision,
                "paper_no_threshold": paper["summary"]["no_threshold"],
                "paper_threshold": paper["summary"].get("threshold"),
                "paper_spread_px": paper["dbn"]["locality"]["median_spread"],
                "paper_dbn_fit_s": paper["timings"]["dbn_fit_s"], "paper_s": t_paper,
                "recommended": summary["recommended"]["no_threshold"],
                "fine_tuned": summary["fine_tuned"]["no_threshold"],
                "recommended_spread_px": rows["dbn"]["locality"]["median_spread"],
                "recommended_dbn_fit_s": rows["timings"]["recommended_dbn_fit_s"],
                "summary": summary, "load": os.getloadavg()}), flush=True)


if __name__ == "__main__":
    main()
