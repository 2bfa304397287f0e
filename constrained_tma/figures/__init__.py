"""The paper's figures 4-9, the efficiency figure, the generic ratio figure and the studies'
figures, drawn from the sweep tables: the draw functions and the figure registry of
:mod:`.registry`, :func:`~.save.save_figures`, which writes every figure of a table, and
:func:`~.studies.save_study_figures`, the studies' (a face: the modules of this folder hold the
code; see :mod:`.registry` for what each figure shows).
"""

from .registry import *  # noqa: F403 (the registry's public names, listed in its __all__)
from .registry import __all__ as _registry_names
from .save import save_figures
from .studies import ALWAYS, STUDIES, STUDY_FIGURES, save_study_figures, study_of

__all__ = [*_registry_names, "save_figures", "ALWAYS", "STUDIES", "STUDY_FIGURES", "save_study_figures", "study_of"]
