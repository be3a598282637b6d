"""What catches a frame of another data set? (issue 11, the "other data set" fault)

On the development worlds (the simulated worlds of seeds 1, 2, 3, never the default
seed-0 world the README reports), a model of the simulated world is shown photographs
(the Places365 train split, ``reproduce --other``): ``reproduce``'s fault suite answered
98.8-99.1 % of them novel or unknown with the ten statistics of the eighth session.
The missed photographs are rooms (a corridor, a toilet, a kitchen) that are moderately
unusual by several statistics at once and by none past the cut. Two routes, each
measured as ``reproduce``'s novelty section measures (per fault the share of faulty
frames answered novel or unknown, the share of normal test frames called novel, pooled
and per illumination):

- **rules** that let several moderately unusual statistics add up: the sum of the
  models' statistics' ``z`` (``models_sum``), of all of them (``all_sum``), their
  Euclidean norm (``l2``), each scaled as a statistic of its own (median to its 99 %
  quantile on the held-out frames) and joined to the max rule, the cut again the 0.99
  quantile of the held-out frames;
- **the black level**: the darkest pixel of the tiny image (``min``) or its 1 / 2 / 5 %
  quantile, one-sided (novel when darker), as an 11th statistic of the max rule;
- and, as a check, the library's own ``NoveltyDetector`` on the eleven statistics (the
  darkest pixel taken): the same decisions as ``max + darkest pixel, min``.

Everything a candidate needs is cached by ``study_orientation.py`` (its ``prepare``:
the paper alphabet of each world, the statistics and tiny images of the held-out, test
and faulty frames); the orientation column is the library's network, refitted here
(``OrientationMLP(random_state=0)``, cached under ``--cache``), the darkest-pixel column
computed from the tiny images (the cached matrices have ten columns).

    OMP_NUM_THREADS=1 python benchmarks/study_novelty_other.py [--world-seeds 1,2,3]
"""

import argparse
import json
import os
from pathlib import Path

import numpy as np

TEN = ("free_energy", "upside_down", "mean", "contrast", "roughness_x", "roughness_y",
       "upright", "orientation", "neighbour", "clipped")


def load(seed, cache):
    """The cached study data of ``seed`` and the ten statistics (held, test, fault) with
    the library's orientation network in its column."""
    from tinyplaces.recognition.novelty import OrientationMLP

    root = cache if seed == 1 else cache / f"seed{seed}"
    P = dict(np.load(root / "paper.npz"))
    net_cache = root / "orientation_now.npz"
    if net_cache.exists():
        cols = dict(np.load(net_cache))
    else:
        net = OrientationMLP(random_state=0).fit(P["T_fit"])
        cols = {k: net.decision_function(P[f"T_{k}"]) for k in ("held", "test", "fault")}
        np.savez(net_cache, **cols)
    S = {}
    for k in ("held", "test", "fault"):
        S[k] = P[f"S_{k}"][:, :len(TEN)].copy()
        S[k][:, TEN.index("orientation")] = cols[k]
    return P, S


def _ten(S):
    """The ten statistics with a zero 11th column, as the detector wants them (a zero
    darkest pixel left out: the detector below uses only the ten)."""
    return np.concatenate([S, np.zeros((len(S), 1))], axis=1)


def _joined(zh, zs, extra_h, extra_s, side):
    """The max rule with one more statistic, scaled as the detector scales one."""
    c = np.median(extra_h)
    if side == "high":
        scale = max(np.quantile(extra_h, 0.99) - c, 1e-12)
        return np.maximum(zh, (extra_h - c) / scale), [np.maximum(z, (e - c) / scale)
                                                       for z, e in zip(zs, extra_s, strict=True)]
    from tinyplaces.recognition.novelty import _MIN_SCALE

    scale = max(c - np.quantile(extra_h, 0.01), _MIN_SCALE["darkest"])
    return np.maximum(zh, (c - extra_h) / scale), [np.maximum(z, (c - e) / scale)
                                                   for z, e in zip(zs, extra_s, strict=True)]


def candidates(P, S):
    """name -> (novel test frames, novel faulty frames)."""
    from tinyplaces.recognition.novelty import MODEL_STATISTICS, NoveltyDetector

    ten = list(TEN)
    det = NoveltyDetector(statistics=ten).fit(_ten(S["held"]))
    Z = {k: det._z(_ten(S[k]))[:, :len(ten)] for k in S}
    mods = [ten.index(n) for n in MODEL_STATISTICS]
    combos = {"models_sum": lambda z: z[:, mods].clip(0).sum(1),
              "all_sum": lambda z: z.clip(0).sum(1),
              "l2": lambda z: np.sqrt((z.clip(0) ** 2).sum(1))}
    pixels = {k: np.asarray(P[f"T_{k}"], np.float64).reshape(len(P[f"T_{k}"]), -1)
              for k in S}
    dark = {"min": lambda X: X.min(1), "1 % quantile": lambda X: np.quantile(X, 0.01, 1),
            "2 % quantile": lambda X: np.quantile(X, 0.02, 1),
            "5 % quantile": lambda X: np.quantile(X, 0.05, 1)}
    out = {}
    top = {k: Z[k].max(1) for k in Z}
    out["max of the ten (the eighth session's rule)"] = (top["test"], top["fault"],
                                                         top["held"])
    for name, f in combos.items():
        h, (t, fl) = _joined(top["held"], [top["test"], top["fault"]], f(Z["held"]),
                             [f(Z["test"]), f(Z["fault"])], "high")
        out[f"max + {name}"] = (t, fl, h)
    for name, f in dark.items():
        h, (t, fl) = _joined(top["held"], [top["test"], top["fault"]], f(pixels["held"]),
                             [f(pixels["test"]), f(pixels["fault"])], "low")
        out[f"max + darkest pixel, {name}"] = (t, fl, h)
    rows = {name: (t > np.quantile(h, 0.99), fl > np.quantile(h, 0.99))
            for name, (t, fl, h) in out.items()}
    # what the library does now: its detector on the eleven statistics (the darkest
    # pixel its 11th column); the same decisions as "max + darkest pixel, min"
    eleven = {k: np.concatenate([S[k], pixels[k].min(1)[:, None]], axis=1) for k in S}
    det11 = NoveltyDetector().fit(eleven["held"])
    rows["the library's detector, eleven statistics"] = (det11.predict(eleven["test"]),
                                                         det11.predict(eleven["fault"]))
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--world-seeds", default="1,2,3")
    ap.add_argument("--cache", default=None)
    ap.add_argument("--out", default="benchmarks/results/study_novelty_other.json")
    a = ap.parse_args(argv)
    cache = Path(a.cache or Path(os.environ.get("TINYPLACES_CACHE", "."))
                 / "study_orientation")
    rows = []
    for seed in (int(s) for s in a.world_seeds.split(",")):
        P, S = load(seed, cache)
        for name, (nt, nf) in candidates(P, S).items():
            row = {"world_seed": seed, "candidate": name,
                   "false_novel": {"all": float(nt.mean())}, "faults": {}}
            for c in ("cloudy", "night", "sunny"):
                row["false_novel"][c] = float(nt[P["cond_test"] == c].mean())
            for f in dict.fromkeys(P["fault_name"].tolist()):
                m = P["fault_name"] == f
                row["faults"][f] = float((nf[m] | P["fault_unsure"][m]).mean())
            rows.append(row)
            low = ", ".join(f"{f} {100 * v:.1f}" for f, v in row["faults"].items() if v < 1)
            fn = row["false_novel"]
            print(f"seed {seed} | {name} | false-novel {100 * fn['all']:.2f} % "
                  f"({100 * fn['cloudy']:.1f} / {100 * fn['night']:.1f} / "
                  f"{100 * fn['sunny']:.1f}) | below 100 %: {low or 'none'}", flush=True)
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
