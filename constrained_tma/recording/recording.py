"""A recording read into the package's frame and units, and the Problems it gives (docs/recordings.md).

:func:`read_recording` reads the table (:mod:`.tables`), resolves its header (:mod:`.header`),
reads the delays (:mod:`.delays`), puts the navigation onto the delay times and builds the
presumed array (:mod:`.navigation`), and returns a :class:`Recording`: everything in s and in L,
in the *recording frame* (the recording's east/north metres divided by L, its own origin), the
times as recorded (absolute).

:meth:`Recording.problem` cuts a window out of it in the Problem's frame (DESIGN section 3): the
times minus the first selected time (``t_0 = 0``), the positions minus the observer's position at
the first selected sample (the origin is the observer at the first sample).
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from ..model.problem import Problem
from .delays import delay_columns, gap_notes, sensor_columns, sigma_columns, truth_columns
from .header import SIDES, layer, override, parse_toml, resolve
from .navigation import plausibility_notes, read_navigation
from .tables import read_table
from .units import RecordingError

__all__ = ["Recording", "example_path", "read_recording"]

_PRESUMED = {
    "straight": "presumed array: straight along the heading, o(t) - i L unit(C(t))",
    "tow-path": "presumed array: the tow path, sensor i at arc length i L behind the tow point on the navigation track",
    "sensors": "presumed array: the sensor columns of the recording",
}


def _frozen(array):
    if array is None:
        return None
    array = np.array(array, dtype=float)
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class Recording:
    """Recorded delays and navigation in the package's units (s, L), in the recording frame.

    Attributes
    ----------
    source, nav_source : the recording table and the navigation table (the same when one).
    times : (N,) s as recorded, increasing.
    delays : (N, 2) s, ``[tau_12, tau_23]`` (DESIGN ``tau_1``, ``tau_2``).
    sigma : (N, 2) s, the delays' stds, or None when the recording gives none.
    observer : (N, 2) L, the observer (tow point) at the delay times.
    heading_deg : (N,) deg, the heading of the straight array (:mod:`.navigation`).
    sensors : (N, 3, 2) L, the presumed array.
    spacing_m, sound_speed_mps : L in m, c in m/s.
    side : +1 starboard, -1 port, None unknown.
    presumed : ``"straight"``, ``"tow-path"`` or ``"sensors"``.
    truth : (N, 2) L, the contact's true positions, or None.
    notes : what the reader assumed or did, one sentence each.
    header : the resolved header (nested dict, defaults filled in).
    """

    source: str
    nav_source: str
    times: np.ndarray
    delays: np.ndarray
    sigma: np.ndarray | None
    observer: np.ndarray
    heading_deg: np.ndarray
    sensors: np.ndarray
    spacing_m: float
    sound_speed_mps: float
    side: int | None
    presumed: str
    truth: np.ndarray | None
    notes: tuple[str, ...]
    header: dict

    def __post_init__(self):
        for name in ("times", "delays", "sigma", "observer", "heading_deg", "sensors", "truth"):
            object.__setattr__(self, name, _frozen(getattr(self, name)))

    @property
    def sound_speed(self) -> float:
        """c in L/s: ``sound_speed_mps / spacing_m``."""
        return self.sound_speed_mps / self.spacing_m

    @property
    def samples(self) -> int:
        """Number of delay samples N."""
        return self.times.size

    def _indices(self, index) -> np.ndarray:
        """Sample indices of ``index`` (a slice, an integer index array or a boolean mask), increasing."""
        picked = np.arange(self.samples)[index]
        picked = np.atleast_1d(picked)
        if picked.size == 0:
            raise ValueError(f"{self.source}: index {index!r} selects no samples")
        if np.any(np.diff(picked) <= 0):
            raise ValueError(f"{self.source}: index {index!r}: the selected samples must increase")
        return picked

    def origin(self, index=slice(None)) -> np.ndarray:
        """The observer position (2,) in L, recording frame, at the first sample of ``index``:
        the origin of that window's Problem frame."""
        return self.observer[self._indices(index)[0]].copy()

    def problem(self, index=slice(None), sigma=None, side=None, x0=None) -> Problem:
        """The :class:`~constrained_tma.model.problem.Problem` of the samples ``index``.

        Times minus the first selected time (``t_0 = 0``); sensors minus :meth:`origin` (DESIGN:
        the origin is the observer at the first sample). ``sigma``: a number, (n,) (one per
        sample) or (n, 2) stds in s overriding the recording's; the recording's own when None
        (``ValueError`` when neither is given); a constant std goes to the Problem as one number. ``side``: +1 / -1
        overriding the recording's (``ValueError`` when neither is known). ``x0``: a start in
        that frame, else the Problem's default (the wavefront-curvature fix of the first sample
        with a usable fix; ``ValueError`` when none has one).
        """
        picked = self._indices(index)
        if sigma is None:
            if self.sigma is None:
                raise ValueError(f"{self.source}: the recording gives no sigma (delays.sigma): pass sigma= (s)")
            sigma = self.sigma[picked]
        sigma = np.asarray(sigma, dtype=float)
        if sigma.ndim and sigma.shape not in ((picked.size,), (picked.size, 2)):
            raise ValueError(f"sigma: expected a number or shape ({picked.size}, 2), got {sigma.shape}")
        if sigma.ndim and np.all(sigma == sigma.flat[0]):
            sigma = sigma.flat[0]
        side = self.side if side is None else side
        if side is None:
            raise ValueError(f"{self.source}: the contact's side is unknown (contact.side): pass side=+1 or -1")
        if side not in (1, -1):
            raise ValueError(f"side must be +1 (starboard) or -1 (port), got {side!r}")
        origin = self.observer[picked[0]]
        return Problem(times=self.times[picked] - self.times[picked[0]], delays=self.delays[picked],
                       sensors=self.sensors[picked] - origin, sigma=float(sigma) if sigma.ndim == 0 else sigma,
                       sound_speed=self.sound_speed, side=int(side), x0=x0)

    def truth_state(self, index=slice(None)) -> np.ndarray | None:
        """The true state ``[r_x(0), r_y(0), v_x, v_y]`` in the frame of :meth:`problem` (None
        without truth): the truth at the first selected sample minus :meth:`origin`, and the
        velocity of a least-squares straight line through the truth positions against time over
        the selected samples (exact for a constant-velocity contact)."""
        if self.truth is None:
            return None
        picked = self._indices(index)
        if picked.size < 2:
            raise ValueError(f"{self.source}: a velocity from the truth needs at least 2 samples")
        t = self.times[picked] - self.times[picked].mean()
        r = self.truth[picked]
        velocity = (t @ (r - r.mean(axis=0))) / (t @ t)
        return np.concatenate([r[0] - self.observer[picked[0]], velocity])


def _header(table, header, overrides) -> tuple[dict, set[str]]:
    """The resolved header of the embedded text, the sidecar file ``header`` and ``overrides``."""
    source = table.source
    layers = []
    if table.header_text is not None:
        layers.append((source, layer(parse_toml(table.header_text, source, "embedded header"), source)))
    if header is not None:
        label, path = str(header), Path(header)
        if not path.is_file():
            raise RecordingError(f"{label}: no such header file" if not path.exists() else
                                 f"{label}: not a regular file: a header is a TOML file")
        try:
            text = path.read_bytes().decode("utf-8-sig")
        except (OSError, UnicodeDecodeError) as exc:
            raise RecordingError(f"{label}: cannot be read as UTF-8 text: {exc}") from None
        layers.append((label, layer(parse_toml(text, label), label)))
    overrides = (overrides,) if isinstance(overrides, str) else tuple(overrides)
    layers.append(("overrides", dict(override(text, source) for text in overrides)))
    return resolve(layers, source)


def read_recording(path, nav=None, header=None, overrides=()) -> Recording:
    """Read the recording at ``path`` (CSV or Parquet, docs/recordings.md) into a :class:`Recording`.

    ``nav``: a navigation table's path, overriding ``navigation.file``; ``header``: a sidecar
    header file's path; ``overrides``: ``KEY=VALUE`` strings with dotted keys. Later header
    layers win key by key: embedded, sidecar, overrides. Every refusal is a one-line
    :class:`RecordingError` naming the file, the column or key, and the row.
    """
    table = read_table(path)
    resolved, given = _header(table, header, overrides)
    geometry = resolved["geometry"]
    spacing = geometry["sensor_spacing_m"]
    times, delays = delay_columns(table, resolved)
    sigma, sigma_note = sigma_columns(table, resolved, given)
    notes = gap_notes(times, table.source)
    nav_file = resolved["navigation"].get("file")
    if nav is not None or nav_file is not None:
        nav_path = Path(nav) if nav is not None else Path(path).parent / nav_file
        nav_table = read_table(nav_path, str(nav_path), what="navigation")
        if nav_table.header_text is not None:
            notes.append(f"the leading # lines of {nav_table.source} are ignored: the recording's header applies")
    else:
        nav_table = table
        for key in ("time", "time_unit"):  # one time column: the delays' unless the header says otherwise
            if f"navigation.{key}" not in given:
                resolved["navigation"][key] = resolved["delays"][key]
    navigation = read_navigation(nav_table, resolved["navigation"], spacing, given, times, table.source)
    presumed = resolved["array"]["presumed"]
    if presumed == "straight":
        sensors = navigation.straight_sensors(times)
    elif presumed == "tow-path":
        sensors = navigation.tow_path_sensors(times)
    else:
        sensors = sensor_columns(table, resolved)
    side = SIDES[resolved["contact"]["side"]]
    notes += [*navigation.notes, _PRESUMED[presumed], sigma_note]
    if side is None:
        notes.append("contact side unknown (contact.side): both sides are tried where a side is needed")
    truth = truth_columns(table, resolved, given)
    notes += plausibility_notes(navigation, times, spacing, truth is not None)
    return Recording(source=table.source, nav_source=nav_table.source, times=times, delays=delays, sigma=sigma,
                     observer=navigation.observer(times), heading_deg=navigation.heading(times), sensors=sensors,
                     spacing_m=spacing, sound_speed_mps=geometry["sound_speed_mps"], side=side, presumed=presumed,
                     truth=truth, notes=tuple(notes), header=resolved)


def example_path() -> Path:
    """The example recording shipped with the package (``constrained_tma.scenarios/recordings/example.csv``)."""
    return Path(str(resources.files("constrained_tma.scenarios") / "recordings" / "example.csv"))
