"""Do the tests fail when the code is wrong? Apply known mistakes one at a time and see.

Each mutation below is a text replacement in one source file (the text must occur
exactly once, so a mutation that no longer matches the code is reported, not skipped)
and the tests that should catch it. For each, the source tree ``src/`` is copied to a
temporary folder, the mutation is applied to the copy, and pytest runs the named tests
with that copy first on ``PYTHONPATH``. The working tree is never modified, so an
interrupted run (Ctrl-C, a killed process) leaves nothing to restore.

Before the mutations, the same tests run on the unmodified source: they must pass, or
a failure could not be blamed on the mutation.

    python tools/check_mutations.py             # every mutation, a table at the end
    python tools/check_mutations.py --only hmm  # those whose name contains "hmm"
    python tools/check_mutations.py --list

To add a mutation, append a ``Mutation`` to ``MUTATIONS``. Prints a Markdown table
(mutation, result); exits 1 when a mutation survived or no longer applies.
"""

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
_ORACLES = "tests/rbm/test_oracles.py::"
_ENUMERATION = _ORACLES + "test_hidden_conditional_and_free_energy_match_enumeration"
_GRADIENT = _ORACLES + "test_gaussian_cd_gradient_of_every_parameter_matches_finite_differences"
_VISIBLE = _ORACLES + "test_gaussian_visible_conditional_is_the_minimum_of_the_energy"


@dataclass(frozen=True)
class Mutation:
    name: str            # what the mistake is, in words
    path: str            # the file, relative to the repository root (under src/)
    old: str             # text that occurs exactly once in that file
    new: str             # what it becomes
    tests: tuple         # pytest node ids (files or file::test) that should fail


MUTATIONS = [
    Mutation("Gaussian RBM: hidden input without 1/sigma",
             "src/tinyplaces/rbm/gaussian.py",
             "            v = v * P.inv_sigma\n        return be.affine(v, P.W.T, P.c, out)",
             "            pass\n        return be.affine(v, P.W.T, P.c, out)",
             (_ENUMERATION, _GRADIENT)),
    Mutation("Gaussian RBM: visible-bias gradient without 1/sigma^2",
             "src/tinyplaces/rbm/gaussian.py",
             "g = g * P.inv_sigma ** 2", "g = g",
             (_GRADIENT,)),
    Mutation("Gaussian RBM: weight gradient with v instead of v / sigma",
             "src/tinyplaces/rbm/gaussian.py",
             "        if P.inv_sigma is not None:\n            V *= P.inv_sigma",
             "        if P.inv_sigma is not None:\n            pass",
             (_GRADIENT,)),
    Mutation("Gaussian RBM: visible mean b + hW instead of b + sigma hW",
             "src/tinyplaces/rbm/gaussian.py",
             "        out *= P.sigma\n        out += P.b", "        out += P.b",
             (_VISIBLE, _GRADIENT)),
    Mutation("Gaussian RBM: log-sigma gradient without its v'(hW) term",
             "src/tinyplaces/rbm/gaussian.py",
             "term = ((V - P.b) * P.inv_sigma) ** 2 - V * P.inv_sigma * A",
             "term = ((V - P.b) * P.inv_sigma) ** 2",
             (_GRADIENT,)),
    Mutation("HMM filter: transition matrix transposed in the forward step",
             "src/tinyplaces/recognition/temporal.py",
             "alpha_prev @ self.transmat_", "alpha_prev @ self.transmat_.T",
             ("tests/recognition/test_temporal.py",)),
    Mutation("decide: threshold >= becomes >",
             "src/tinyplaces/recognition/decision.py",
             "accepted = proba.max(axis=1) >= threshold\n",
             "accepted = proba.max(axis=1) > threshold\n",
             ("tests/recognition/test_decision.py",)),
    Mutation("threshold_scores: threshold >= becomes >",
             "src/tinyplaces/recognition/decision.py",
             "accepted = proba.max(axis=1) >= (threshold",
             "accepted = proba.max(axis=1) > (threshold",
             ("tests/recognition/test_decision.py",)),
    Mutation("protocol: the softmax fitted on the test rows of its cell",
             "src/tinyplaces/experiments/protocol.py",
             'soft = make_head("softmax", C=C, max_iter=max_iter).fit(F[tr], labels[tr])',
             'soft = make_head("softmax", C=C, max_iter=max_iter).fit(F[te], labels[te])',
             ("tests/experiments/test_protocol.py",)),
    Mutation("sim kernel: the farthest wall instead of the nearest",
             "src/tinyplaces/sim/_kernels.py",
             "                if t < tbest:", "                if t > tbest or jbest < 0:",
             ("tests/sim/test_sim_kernels.py::"
              "test_kernel_finds_the_nearest_wall_of_a_scalar_solve_on_random_rays",)),
    Mutation("sim kernel: furniture layers kept far to near (drawn near first)",
             "src/tinyplaces/sim/_kernels.py",
             "lt[p - 1] > t:", "lt[p - 1] < t:",
             ("tests/sim/test_sim_kernels.py::test_kernel_ray_cast_equals_the_numpy_reference",)),
    Mutation("sim kernel: sun shadows of the boxes ignored",
             "src/tinyplaces/sim/_kernels.py",
             "if (tau > 1e-3 and sig", "if (tau > 1e3 and sig",
             ("tests/sim/test_sim_kernels.py::test_kernel_irradiance_equals_the_numpy_reference",)),
]


def run_tests(src, tests):
    """Run pytest on ``tests`` with ``src`` first on the path: (return code, failed ids)."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(src)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep)
                      if p and Path(p).resolve() != (ROOT / "src").resolve()]))
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        env.setdefault(var, "1")
    where = subprocess.run([sys.executable, "-c", "import tinyplaces; print(tinyplaces.__file__)"],
                           cwd=ROOT, env=env, capture_output=True, text=True).stdout.strip()
    if not Path(where).resolve().is_relative_to(Path(src).resolve()):
        raise RuntimeError(f"tinyplaces is imported from {where!r}, not from {src}: an "
                           "installed copy shadows PYTHONPATH.")
    proc = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--tb=no", "-rfE",
         *tests], cwd=ROOT, env=env, capture_output=True, text=True)
    failed = re.findall(r"^(?:FAILED|ERROR) (\S+)", proc.stdout, flags=re.MULTILINE)
    return proc.returncode, failed, proc.stdout + proc.stderr


def check(mutation, workdir):
    """Apply ``mutation`` to a fresh copy of src/ under ``workdir``; return the result."""
    target = ROOT / mutation.path
    text = target.read_text()
    count = text.count(mutation.old)
    if count != 1:
        return f"NOT APPLIED: the text occurs {count} times in {mutation.path}"
    copy = Path(workdir) / "src"
    if copy.exists():
        shutil.rmtree(copy)
    shutil.copytree(ROOT / "src", copy, ignore=shutil.ignore_patterns("__pycache__"))
    (Path(workdir) / mutation.path).write_text(text.replace(mutation.old, mutation.new))
    rc, failed, output = run_tests(copy, mutation.tests)
    if rc == 0:
        return "SURVIVED"
    if not failed:
        tail = output.strip().splitlines()[-1:] or ["(no output)"]
        return f"ERROR (pytest exit {rc}: {tail[0]})"
    names = [f"`{name.split('::', 1)[-1]}`" for name in failed]
    more = f" (+{len(names) - 3} more)" if len(names) > 3 else ""
    return "caught by " + ", ".join(names[:3]) + more


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default="", help="only mutations whose name contains this")
    ap.add_argument("--list", action="store_true", help="list the mutations and exit")
    args = ap.parse_args(argv)
    chosen = [m for m in MUTATIONS if args.only.lower() in m.name.lower()]
    if args.list:
        for m in chosen:
            print(f"{m.name}  [{m.path}; {', '.join(m.tests)}]")
        return 0
    tests = sorted({t for m in chosen for t in m.tests})
    rc, failed, output = run_tests(ROOT / "src", tests)
    if rc != 0:
        print(output)
        print("The tests fail on the unmodified source; fix that first:", failed)
        return 2
    rows = []
    with tempfile.TemporaryDirectory(prefix="tinyplaces-mutation-") as workdir:
        for m in chosen:
            result = check(m, workdir)
            print(f"{m.name}: {result}", flush=True)
            rows.append((m.name, result))
    print("\n| mutation | result |\n| --- | --- |")
    for name, result in rows:
        print(f"| {name} | {result} |")
    return 0 if all(r.startswith("caught") for _, r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
