"""rospy is imported by `tinyplaces node` only: every other module and command loads, and
runs, without it (and without Debian's packages on the path)."""

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

PROBE = """
import importlib, pkgutil, sys
before = list(sys.path)
import tinyplaces
for m in pkgutil.walk_packages(tinyplaces.__path__, "tinyplaces."):
    if m.name != "tinyplaces.cli.__main__":
        importlib.import_module(m.name)
from typer.testing import CliRunner
from tinyplaces.cli import app
for args in (["--help"], ["node", "--help"], ["predict", "--help"]):
    assert CliRunner().invoke(app, args).exit_code == 0, args
leaked = sorted(k for k in sys.modules if k.split(".")[0] in ("rospy", "rosgraph", "genpy"))
assert not leaked, leaked
assert sys.path == before, [p for p in sys.path if p not in before]
print("ok")
"""


def test_no_module_and_no_command_but_node_imports_rospy():
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        p for p in [str(ROOT / "src"), os.environ.get("PYTHONPATH")] if p))
    res = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True,
                         timeout=300, env=env)
    assert res.returncode == 0 and res.stdout.strip() == "ok", res.stderr[-2000:]
