"""Recorded delays and navigation (docs/recordings.md): the header (:mod:`.header`), the tables
(:mod:`.tables`), the delay columns (:mod:`.delays`), the navigation and presumed arrays
(:mod:`.navigation`), the :class:`Recording` and its Problems (:mod:`.recording`), and writing
(:mod:`.write`). A face: these are their public names."""

from .recording import Recording, example_path, read_recording
from .units import RecordingError
from .write import write_recording, write_scenario_recording

__all__ = ["Recording", "RecordingError", "example_path", "read_recording", "write_recording",
           "write_scenario_recording"]
