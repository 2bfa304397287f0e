"""Loading scenarios: a built-in by name or a TOML file by path, read and handed to
:meth:`~constrained_tma.scenario.scenario.Scenario.from_dict`, every failure a one-line
:class:`~constrained_tma.scenario.schema.ScenarioError` naming the file."""

from __future__ import annotations

import stat
import tomllib
from importlib import resources
from pathlib import Path

from .scenario import Scenario
from .schema import ScenarioError

__all__ = ["builtin_scenarios", "load_scenario", "read_text"]


def builtin_scenarios() -> list[str]:
    """Names of the scenarios shipped in ``constrained_tma.scenarios``."""
    files = resources.files("constrained_tma.scenarios").iterdir()
    return sorted(f.name[:-5] for f in files if f.name.endswith(".toml"))


def _kind(path: Path) -> str:
    """What a path that is not a regular file or a directory is."""
    mode = path.stat().st_mode
    kinds = ((stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
             (stat.S_ISSOCK, "a socket"))
    return next((name for test, name in kinds if test(mode)), "not a file")


def read_text(path: Path, source: str, error: type[Exception], what: str, encoding: str = "utf-8") -> str:
    """The text of the file ``path``, every failure one ``error`` naming ``source``: bytes that are
    not UTF-8 (``what``: what the file should have been, for the message), or a failed read."""
    try:
        return path.read_bytes().decode(encoding)
    except UnicodeDecodeError as exc:
        raise error(f"{source}: not UTF-8 text (byte {exc.start}): {what}") from None
    except OSError as exc:
        raise error(f"{source}: cannot be read: {exc.strerror or exc}") from None


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a built-in scenario by name (``"fig6"``) or a TOML file by path (UTF-8 TOML; an empty
    name, a directory, a FIFO or device, a missing or unreadable file, or bytes that are not
    UTF-8: a ScenarioError)."""
    text_path = str(name_or_path)
    if not text_path:
        raise ScenarioError("the scenario argument is empty: give a built-in name or the path of a TOML file")
    path = Path(text_path)
    if path.suffix == ".toml" or path.exists():
        if path.is_dir():
            raise ScenarioError(f"{text_path}: is a directory, not a scenario file")
        if path.exists() and not path.is_file():  # never opened: a FIFO would block the read
            raise ScenarioError(f"{text_path}: exists but is not a regular file ({_kind(path)}): "
                                "a scenario is a TOML file")
        if not path.is_file():
            raise ScenarioError(f"{text_path}: no such scenario file")
        source = str(path)
        text = read_text(path, source, ScenarioError, "a scenario is a TOML file")
    else:
        entry = resources.files("constrained_tma.scenarios") / f"{text_path}.toml"
        if not entry.is_file():
            raise ScenarioError(f"unknown scenario {text_path!r}: not a file, and not a built-in "
                                f"({', '.join(builtin_scenarios())})")
        source, text = f"{text_path}.toml", entry.read_text()
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: malformed TOML: {exc}") from None
    except RecursionError:  # tomllib parses nested arrays and tables recursively
        raise ScenarioError(f"{source}: malformed TOML: arrays or tables nested too deeply to read") from None
    return Scenario.from_dict(data, source=source)
