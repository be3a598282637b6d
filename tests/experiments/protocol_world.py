"""A small COLD-like world (tiny-image arrays) on which the recognizer is far above chance,
for the tests of the Table 1 protocol and its report (tests/experiments/)."""

import numpy as np

from tinyplaces.datasets import FrameIndex
from tinyplaces.experiments import cold_cells, run_protocol

ROOMS = ["CR", "KT", "PA", "1PO", "2PO"]
CHANCE = 1 / len(ROOMS)  # every room is visited equally long: 20 % by guessing or majority
CONDS = {"cloudy": 1.0, "night": 0.8, "sunny": 1.15}  # illumination: a brightness gain
# DBN settings that learn this world in a second: with the default learning rates
# (0.002 / 0.02) 3-20 epochs left the DBN features at 21-32 % on such worlds (the world
# before this one: 27.6 % with 4 rooms, chance 25 %). The whitening is the paper's row's
# (epsilon 0.01), for which the tests' figures were measured (the recognizer's default,
# epsilon 0.001 at unit variance, needs more frames than this world's 2,400).
FAST_DBN = {"hidden_layer_sizes": (32, 16), "n_iter": 10, "batch_size": 20,
            "whitening_params": {"epsilon": 0.01, "unit_variance": False},
            "dbn_params": {"layer_params": [{"learning_rate": 0.01},
                                            {"learning_rate": 0.05}]}}


def world(seed=0, per_room=20, visits=2, p_blend=0.5):
    """Two labs x 3 illuminations x 2 runs of a robot visiting 5 rooms.

    Each room is a smooth random view (Gaussian-filtered noise). Each run visits every
    room ``visits`` times in random order and stays ``per_room`` frames (a temporal
    filter has runs to use). With probability ``p_blend`` a frame looks partly into
    another room (a 30-70 % blend, as in a doorway): those frames are ambiguous, so the
    softmax is unsure of them and the threshold has something to reject. Pixel noise of
    standard deviation 0.02-0.15, then the illumination's gain.
    """
    from scipy.ndimage import gaussian_filter

    rng = np.random.default_rng(seed)
    protos = {}
    for r in ROOMS:
        p = gaussian_filter(rng.standard_normal((24, 32)), 1.0)
        protos[r] = 0.5 + 0.25 * p / p.std()
    cols = {k: [] for k in ("label", "category", "lab", "part", "sequence", "sequence_id",
                            "condition")}
    tiny = []
    for lab in ("labA", "labB"):
        for cond, gain in CONDS.items():
            for k in (1, 2):
                seq = f"seq1_{cond}{k}"
                order = np.concatenate([rng.permutation(ROOMS) for _ in range(visits)])
                for r in np.repeat(order, per_room):
                    view = protos[r]
                    if rng.random() < p_blend:
                        a = rng.uniform(0.3, 0.7)
                        view = (1 - a) * view + a * protos[rng.choice(
                            [o for o in ROOMS if o != r])]
                    noise = rng.uniform(0.02, 0.15) * rng.standard_normal((24, 32))
                    tiny.append(np.clip(gain * view + noise, 0, 1))
                    for c, v in zip(cols, [r, r, lab, "A", seq, f"{lab}/{seq}", cond],
                                    strict=True):
                        cols[c].append(v)
    return FrameIndex(cols), np.array(tiny, dtype=np.float32)


def run_world(idx, tiny, labels=None, **kw):
    labels = idx["category"] if labels is None else labels
    return run_protocol(tiny, labels, cold_cells(idx), sequence_ids=idx["sequence_id"],
                        **{**FAST_DBN, "C": 0.1, "random_state": 0, **kw})
