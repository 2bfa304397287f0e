"""Arguments of the ``ctma`` command checked as they are parsed, safe output names, and how a
command ends (exit statuses, SIGTERM, a closed pipe): the parts :mod:`constrained_tma.cli.main` shares.

Every numeric flag has an ``argparse`` ``type=`` function here, so a bad number is a usage
error (exit 2, one line naming the flag and the value) before anything is loaded or solved:

===================  ==============================================================
flag                 accepted
===================  ==============================================================
``--seed``           an integer >= 0 (``numpy.random.SeedSequence`` takes no negatives)
``--run``            an integer >= 0 (a Monte Carlo run index)
``--workers``        an integer >= 1, at most :data:`MAX_WORKERS` (1024)
``--batch-size``     an integer >= 1
``--frequency``      a finite number >= 0 cycles per window; once the scenario is known,
                     also at most N/2 (N samples: the Nyquist-like limit of the window)
``--amplitude``      a finite number
``--delay-std``      a finite number >= 0 seconds
``--dask-timeout``   a finite number > 0 seconds, at most :data:`MAX_DASK_TIMEOUT_S` (one day)
``--solver``         non-empty names (``--solver a,b`` or repeated; ``,`` alone is refused)
``--option``         ``KEY=VALUE``, KEY a name, VALUE a TOML value (bare words are strings)
``--out``            a non-empty path (so are ``--from`` and ``--scenario``): ``""`` is
                     refused, not taken for the default name
===================  ==============================================================

Every integer flag is also at most ``2**63 - 1`` (an int64, as the scenario file's seeds):
a larger one would overflow where NumPy or the store takes it.

Output names derived from a scenario (its ``name``, a mode label) go through
:func:`safe_file_stem`: every run of characters other than ASCII letters, digits, ``-``,
``_`` and ``.`` (so every path separator, ``:``, space and non-ASCII letter) is *replaced*
by ``_``, and leading dots are dropped (no ``..``, no hidden files); a name with nothing left
is *refused*. The result is a single path component, so the file stays in the output folder.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import signal
import sys
import tomllib

from ..dispatch import resolve_options
from ..model.starts import MAX_STARTS
from ..scenario.limits import frequency_reason
from ..solvers import get_solver
from ..study import harness
from ..study.executors import DEFAULT_DASK_TIMEOUT_S
from ..study.storage import StoreError, read_provenance, read_table

__all__ = ["Terminated", "add_executor_arguments", "checked_options", "add_option_argument", "add_quick_argument",
           "add_solver_argument", "check_frequency", "dask_timeout", "finite_float", "frequency", "nonempty_path",
           "nonnegative_float", "nonnegative_int", "option_pair", "positive_float", "positive_int", "read_sweep_table",
           "run_command", "safe_file_stem", "say", "solver_list", "solver_options", "solver_options_of",
           "worker_count"]

_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")
_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_BARE_WORD = re.compile(r"[A-Za-z_][A-Za-z0-9_.+-]*\Z")
EXIT_FAILURE = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130
EXIT_BROKEN_PIPE = 128 + signal.SIGPIPE   # 141
EXIT_TERMINATED = 128 + signal.SIGTERM    # 143
_TERMINATED = False  # set by the SIGTERM handler
MAX_STEM = 120  # characters: well inside every file system's name limit, with room for suffixes
MAX_INT = 2**63 - 1  # every integer flag: an int64, as the scenario file's seeds
MAX_WORKERS = 1024  # --workers: local processes (each a Python interpreter with NumPy)
MAX_DASK_TIMEOUT_S = 86_400.0  # --dask-timeout: one day


# -- numbers ------------------------------------------------------------------------------
def _integer(text: str, least: int, most: int = MAX_INT) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= {least}, got {text!r}") from None
    if value < least:
        raise argparse.ArgumentTypeError(f"must be an integer >= {least}, got {text!r}")
    if value > most:
        limit = "2**63 - 1 (int64)" if most == MAX_INT else str(most)
        raise argparse.ArgumentTypeError(f"must be an integer <= {limit}, got {text!r}")
    return value


def _number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


def nonnegative_int(text: str) -> int:
    return _integer(text, 0)


def positive_int(text: str) -> int:
    return _integer(text, 1)


def start_count(text: str) -> int:
    """``--starts``: an integer from 1 to :data:`~constrained_tma.model.starts.MAX_STARTS`."""
    return _integer(text, 1, MAX_STARTS)


def worker_count(text: str) -> int:
    """``--workers``: an integer from 1 to :data:`MAX_WORKERS`."""
    return _integer(text, 1, MAX_WORKERS)


def finite_float(text: str) -> float:
    return _number(text)


def nonnegative_float(text: str) -> float:
    value = _number(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return value


def positive_float(text: str) -> float:
    value = _number(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return value


def dask_timeout(text: str) -> float:
    """``--dask-timeout``: seconds, > 0 and at most :data:`MAX_DASK_TIMEOUT_S` (a larger one
    would overflow the event loop's timer, or wait past any use)."""
    value = positive_float(text)
    if value > MAX_DASK_TIMEOUT_S:
        raise argparse.ArgumentTypeError(f"must be at most {MAX_DASK_TIMEOUT_S:g} seconds (one day), got {text!r}")
    return value


def frequency(text: str) -> float:
    """f_n in cycles per window: finite and >= 0 here; the N/2 cap is :func:`check_frequency`."""
    return nonnegative_float(text)


def check_frequency(value: float, samples: int) -> None:
    """Refuse f_n above N/2 cycles per window: a sampled window of N points cannot show more."""
    reason = frequency_reason(value, samples)
    if reason:
        raise ValueError(f"--frequency {value:g}: {reason}")


# -- names --------------------------------------------------------------------------------
def nonempty_path(text: str) -> str:
    """A path flag's value; ``""`` is refused (it would silently stand for the default)."""
    if not text:
        raise argparse.ArgumentTypeError("empty path")
    return text


def solver_list(text: str) -> list[str]:
    """``a,b`` -> ``["a", "b"]``; an empty name (``,``, ``a,,b``, ``""``) is refused."""
    names = [name.strip() for name in text.split(",")]
    if not all(names):
        raise argparse.ArgumentTypeError(f"expected solver names separated by commas, got {text!r}")
    return names


def option_pair(text: str) -> tuple[str, object]:
    """``KEY=VALUE`` -> ``(KEY, value)``: VALUE read as TOML (``1e-12``, ``false``, ``"osqp"``,
    ``[1, 2]``), a bare word (``exact``) as a string."""
    key, sep, raw = text.partition("=")
    key, raw = key.strip(), raw.strip()
    if not sep or not _KEY.match(key) or not raw:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE (e.g. tol=1e-12), got {text!r}")
    try:
        return key, tomllib.loads(f"value = {raw}")["value"]
    except tomllib.TOMLDecodeError:
        if _BARE_WORD.match(raw):
            return key, raw
        raise argparse.ArgumentTypeError(f"{key}: {raw!r} is not a TOML value (quote a string: "
                                         f"{key}='\"...\"')") from None


def _typed(solver: str, key: str, value, default):
    """``value`` in the type of the solver's default (an integer where a float is expected is
    widened); a value of another kind is refused. A default of None takes anything."""
    if default is None or key == "x0":
        return value
    if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    kinds = (bool,) if isinstance(default, bool) else (type(default),)
    if isinstance(value, kinds) and not (isinstance(value, bool) and not isinstance(default, bool)):
        return value
    raise ValueError(f"--option {key}={value!r}: solver {solver!r} expects {type(default).__name__} "
                     f"(default {default!r})")


def solver_options(pairs, defaults: dict[str, dict]) -> dict[str, dict]:
    """``--option`` pairs -> solver name -> its options: each pair goes to every solver of
    ``defaults`` (name -> that solver's ``defaults``) that has the option (every solver takes
    ``x0``). An option no solver has is refused, listing each solver's valid options."""
    out: dict[str, dict] = {name: {} for name in defaults}
    for key, value in pairs or ():
        takers = [name for name, known in defaults.items() if key in known or key == "x0"]
        if not takers:
            valid = "; ".join(f"{name}: {', '.join(['x0', *sorted(known)])}" for name, known in defaults.items())
            raise ValueError(f"--option {key}: no selected solver has this option (valid: {valid})")
        for name in takers:
            out[name][key] = _typed(name, key, value, defaults[name].get(key))
    return {name: opts for name, opts in out.items() if opts}


def safe_file_stem(name: str, what: str = "scenario name") -> str:
    """``name`` as one safe file-name component (see the module docstring); ValueError if empty."""
    stem = _UNSAFE.sub("_", str(name)).lstrip(".")[:MAX_STEM]
    if not stem.strip("._-"):
        raise ValueError(f"{what} {name!r} gives no usable file name (letters, digits, -_. are kept); "
                         "pass --out")
    return stem


# -- argument groups shared by the commands ------------------------------------------------
def add_executor_arguments(p) -> None:
    g = p.add_argument_group("execution")
    g.add_argument("--workers", type=worker_count, default=None,
                   help=f"local worker processes, 1 to {MAX_WORKERS} (default: the number of cores; 1: in this process)")
    g.add_argument("--dask", metavar="ADDRESS", default=None,
                   help="run on a Dask scheduler at ADDRESS, or 'local' to start a LocalCluster of --workers")
    g.add_argument("--dask-timeout", type=dask_timeout, default=DEFAULT_DASK_TIMEOUT_S, metavar="SECONDS",
                   help=f"give up connecting to --dask after this long, > 0 and at most {MAX_DASK_TIMEOUT_S:g} "
                        f"(default {DEFAULT_DASK_TIMEOUT_S:g})")
    g.add_argument("--batch-size", type=positive_int, default=None, metavar="B",
                   help="realizations per batch, >= 1 (one saved part each; default: automatic, at most 16)")
    g.add_argument("--quiet", action="store_true",
                   help="no progress bar (it is off anyway when stderr is not a terminal)")


def add_solver_argument(p, what: str) -> None:
    p.add_argument("--solver", action="append", type=solver_list, metavar="NAME",
                   help=what + " (repeat, or comma-separated)")


def add_option_argument(p) -> None:
    """``--option KEY=VALUE`` and ``--starts K``, the solve's settings."""
    p.add_argument("--option", action="append", type=option_pair, metavar="KEY=VALUE",
                   help="solver option (repeatable), VALUE in TOML: tol=1e-12, hessian=exact, phase_one=false; "
                        "given to every selected solver that has KEY (see their defaults)")
    p.add_argument("--starts", type=start_count, metavar="K",
                   help=f"starts per solve, 1 to {MAX_STARTS}: the best of the fix, the course branches, the "
                        "mirror and seeded spreads (default: the scenario's [estimator] starts, else 1)")


def add_quick_argument(p, frequencies: int = 9, runs: int = 5) -> None:
    p.add_argument("--quick", action="store_true",
                   help=f"coarse grid: at most {frequencies} frequencies and {runs} Monte Carlo runs")


# -- things the commands share ------------------------------------------------------------
def say(message: str) -> None:
    """A one-line note or error on stderr."""
    print(" ".join(str(message).split()), file=sys.stderr)


def checked_options(pairs, solvers) -> dict:
    """``--option`` pairs as solver -> options (:func:`solver_options`), each solver's checked by
    the front door's rules (``resolve_options``) before anything runs."""
    options = solver_options(pairs, {name: get_solver(name).defaults for name in solvers})
    for name, opts in options.items():
        try:
            resolve_options(get_solver(name), opts)
        except ValueError as exc:
            raise ValueError(f"--option for {name}: {exc}") from None
    return options


def solver_options_of(args, scenario, solvers) -> dict:
    """``--option`` pairs -> solver -> options, refused before solving if no selected solver has
    one, if a value has the wrong type, or if a solver's ``check()`` refuses a value (a mode it
    accepts without the options but not with them)."""
    if not getattr(args, "option", None):
        return {}
    solvers = harness.check_solvers(solvers, {})
    options = checked_options(args.option, solvers)
    before = harness.unsupported(scenario, solvers)
    for (solver, mode), reason in harness.unsupported(scenario, solvers, options).items():
        if (solver, mode) not in before:
            raise ValueError(f"--option for {solver} (mode {mode!r}): {reason}")
    return options


def read_sweep_table(path):
    """(table, recorded scenario dict or None); a file that is not a sweep table is one line naming it."""
    try:
        return read_table(path), (read_provenance(path) or {}).get("scenario")
    except StoreError:  # no such file, a wrong suffix: already one line naming it
        raise
    except (ValueError, KeyError, TypeError, OSError):  # pandas/pyarrow on a file that is not a sweep table
        raise ValueError(f"{path}: not a sweep table (ctma sweep --out writes one)") from None


class Terminated(BaseException):
    """SIGTERM arrived (a BaseException, so no ``except Exception`` around a solve swallows it)."""


def _on_sigterm(signum, frame):
    global _TERMINATED
    _TERMINATED = True
    signal.signal(signal.SIGTERM, signal.SIG_IGN)  # one is enough: let the clean-up finish
    raise Terminated


def _silence_stdout() -> None:
    """After a broken pipe: point stdout at /dev/null so the flush at exit cannot complain."""
    try:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):  # stdout without a file descriptor (captured in tests)
        pass

def run_command(handler, args) -> int:
    """``handler(args)``'s exit status, with every way it can end as one line on stderr (see
    :mod:`constrained_tma.cli.main` for the statuses). SIGTERM raises :class:`Terminated` in the main
    thread, so the executor's clean-up ends the worker pool (no leaked semaphores) and the
    store keeps the finished batches, as for Ctrl-C."""
    from concurrent.futures.process import BrokenProcessPool

    try:
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:  # not the main thread: leave SIGTERM alone
        previous = None
    try:
        code = handler(args)
        sys.stdout.flush()  # here, so a closed pipe is caught below and not at interpreter exit
        return code
    except BrokenPipeError:
        _silence_stdout()
        return EXIT_BROKEN_PIPE
    except Terminated:
        say("ctma: terminated; the rows of finished batches are saved: rerun the same command to resume")
        return EXIT_TERMINATED
    except KeyboardInterrupt:
        say("ctma: interrupted; the rows of finished batches are saved: rerun the same command to resume")
        return EXIT_INTERRUPTED
    except BrokenProcessPool as exc:
        if _TERMINATED:  # SIGTERM sent to the whole process group reached the workers first
            say("ctma: terminated; the rows of finished batches are saved: rerun the same command to resume")
            return EXIT_TERMINATED
        say(f"ctma: error: a worker process died ({exc}); finished batches are saved: rerun to resume")
        return EXIT_FAILURE
    except (ValueError, ImportError, OSError) as exc:  # ScenarioError, StoreError, ExecutorError, missing files
        say(f"ctma: error: {exc}")
        return EXIT_USAGE
    except Exception as exc:  # noqa: BLE001 -- a programming error (constrained_tma.numerics.failures): one line
        say(f"ctma: internal error: {type(exc).__name__}: {exc} (a bug in constrained-tma or a solver "
            "library, please report it; the rows of finished batches are saved)")
        return EXIT_FAILURE
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
