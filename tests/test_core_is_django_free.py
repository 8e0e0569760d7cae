"""The numeric core must import and run with Django absent."""

import subprocess
import sys


def test_it_imports_every_module_without_django() -> None:
    code = (
        "import sys, importlib, pkgutil; sys.modules['django'] = None; sys.modules['rest_framework'] = None\n"
        "import estimation\n"
        "names = [m.name for m in pkgutil.walk_packages(estimation.__path__, 'estimation.')]\n"
        "assert 'estimation.methods.default' in names and 'estimation.tools.cli' in names, names\n"
        "[importlib.import_module(n) for n in names if n != 'estimation.__main__']\n"
        "assert 'django' not in [m.split('.')[0] for m in sys.modules if sys.modules[m] is not None]\n"
        "print(estimation.__version__)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == __import__("estimation").__version__
