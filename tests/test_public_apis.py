"""The package calls numpy and scipy through their public names only: a leading underscore is
no API (it changes without notice). The source files of the package and its solvers are read as
text, so the test holds whichever versions are installed."""

from __future__ import annotations

import re
from pathlib import Path

import constrained_tma
from constrained_tma import solvers

PRIVATE = re.compile(r"(from|import) +(numpy|scipy)(\.\w+)*\._\w"           # from numpy.linalg._x import ...
                     r"|from +(numpy|scipy)[\w.]* +import +\(?\s*_\w"         # from scipy.optimize import _x
                     r"|\b(numpy|np|scipy)(\.\w+)*\._[a-z]\w*")              # np.linalg._umath_linalg


def _sources():
    for root in (Path(constrained_tma.__file__).parent, Path(solvers.__file__).parent):
        yield from sorted(root.rglob("*.py"))


def test_the_pattern_finds_private_names():
    for line in ("from numpy.linalg import _umath_linalg as lapack", "from scipy.optimize._slsqplib import slsqp",
                 "x = np.linalg._umath_linalg.qr_r_raw(a)", "from scipy.optimize import _minpack"):
        assert PRIVATE.search(line), line
    for line in ("from scipy.linalg import get_lapack_funcs", "np.linalg.qr(a)", "from numpy import ndarray"):
        assert not PRIVATE.search(line), line


def test_no_private_numpy_or_scipy_name_in_the_package():
    found = [f"{path.name}:{k}: {line.strip()}" for path in _sources()
             for k, line in enumerate(path.read_text().splitlines(), 1) if PRIVATE.search(line)]
    assert list(_sources()) and not found, "\n".join(found)
