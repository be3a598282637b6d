"""Which upside-down frames the novelty model misses: are they their own vertical mirror?

rot180(t) = hflip(vflip(t)): where a frame is close to its vertical mirror (vflip t ~ t,
e.g. a plain wall), its upside-down copy is close to the left-right mirror of the
upright frame, itself an upright frame that the classifier learns too; no statistic of
one frame can tell the two apart. Measures, for the upside-down fault frames of
``study_orientation.py``'s cached alphabet (run that first for the world seed), the
vertical-mirror distance ``|t - vflip t| / std t`` of the upright frame, for the frames
answered novel or unknown and for the missed ones, with the default orientation network
(``OrientationMLP(random_state=0)``) fitted as the study fits it. Prints; asserts nothing.

    python benchmarks/study_orientation_symmetry.py --world-seed 3 [--settings paper]
"""

import argparse
import os
from pathlib import Path

import numpy as np


def vertical_mirror_distance(tiny):
    """``|t - vflip t| / std t`` (RMS over the pixels) of each tiny image, (n,)."""
    T = np.asarray(tiny, dtype=np.float64).reshape(-1, 24, 32)
    sd = T.std(axis=(1, 2)) + 1e-6
    return np.sqrt(((T - T[:, ::-1, :]) ** 2).mean(axis=(1, 2))) / sd


def main(argv=None):
    from tinyplaces.recognition.novelty import STATISTICS, NoveltyDetector, OrientationMLP

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--world-seed", type=int, default=3)
    ap.add_argument("--settings", default="paper")
    ap.add_argument("--cache", default=None, help="study_orientation.py's --cache")
    a = ap.parse_args(argv)
    cache = Path(a.cache or Path(os.environ.get("TINYPLACES_CACHE", ".")) / "study_orientation")
    cache = cache if a.world_seed == 1 else cache / f"seed{a.world_seed}"
    P = dict(np.load(cache / f"{a.settings}.npz"))
    net = OrientationMLP(random_state=0).fit(P["T_fit"])
    k = list(STATISTICS).index("orientation")
    S = {}
    for key in ("held", "fault"):
        S[key] = P[f"S_{key}"].copy()
        S[key][:, k] = net.decision_function(P[f"T_{key}"])
    det = NoveltyDetector().fit(S["held"])
    up = P["fault_name"] == "upside_down"
    caught = det.predict(S["fault"][up]) | P["fault_unsure"][up]
    # of the upright frames; the same of their rotated copies (rot180 keeps the measure)
    d = vertical_mirror_distance(P["T_fault"][up])
    print(f"world seed {a.world_seed}, {a.settings}: upside-down answered novel or unknown "
          f"{caught.mean():.4f} of {len(caught)} ({(~caught).sum()} missed)")
    for name, m in (("caught", caught), ("missed", ~caught)):
        q = np.quantile(d[m], [0.1, 0.5, 0.9]) if m.any() else [np.nan] * 3
        print(f"  {name}: |t - vflip t| / std t at the 10th / 50th / 90th percentile "
              f"{q[0]:.2f} / {q[1]:.2f} / {q[2]:.2f}")
    for cut in (0.5, 0.7, 0.9):
        low = d < cut
        print(f"  below {cut}: {low.mean():.2%} of the frames, caught "
              f"{caught[low].mean() if low.any() else np.nan:.1%}, "
              f"{(low & ~caught).sum() / max((~caught).sum(), 1):.1%} of the missed")
    order = np.argsort(d)
    deciles = [caught[part].mean() for part in np.array_split(order, 10)]
    print("  caught by decile of the distance, lowest first:",
          " ".join(f"{c:.1%}" for c in deciles))


if __name__ == "__main__":
    main()
