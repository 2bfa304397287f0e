import sys
from pathlib import Path

TESTS = Path(__file__).resolve().parent
ROOT = TESTS.parent

# The package is tested as installed (``pip install .`` or ``-e .``): its solvers and scenarios
# live in top-level folders that only the installed layout maps into ``constrained_tma``
# (pyproject ``package-dir``). ``python -m pytest`` puts the checkout's root on sys.path, where
# the bare ``constrained_tma/`` folder would shadow the installed package; drop it.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != ROOT]
# The test catalogue is a plain module beside the tests.
sys.path.insert(0, str(TESTS))
