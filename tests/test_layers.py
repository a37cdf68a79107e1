"""The import layers of docs/architecture.md hold: pyproject.toml's [tool.importlinter]
contracts, checked by import-linter's ``lint-imports`` over this tree's packages."""

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_no_package_imports_a_layer_above_it():
    exe = Path(sys.executable).parent / "lint-imports"
    assert exe.exists(), f"{exe} is missing: install the test extras (pip install -e '.[test]')"
    # This tree first on the path (not another checkout's editable install); no cache files here.
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    out = subprocess.run([str(exe), "--no-cache", str(ROOT / "pyproject.toml")], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, f"import contracts broken:\n{out.stdout}\n{out.stderr}"
    assert "0 broken" in out.stdout, out.stdout
