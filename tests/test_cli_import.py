"""`calib --help` loads the command line only: each verb imports its heavy dependencies when it runs."""
import subprocess
import sys

HEAVY = ("pandas", "statsmodels", "matplotlib", "scipy", "dask", "calib.stages.workflow", "calib.model.simulate")


def test_help_imports_no_heavy_module():
    code = ("import sys; from calib.cli import app; from typer.testing import CliRunner; "
            "res = CliRunner().invoke(app, ['--help']); assert res.exit_code == 0, res.output; "
            f"print(' '.join(m for m in {HEAVY!r} if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == []
