"""The paper's experiments as resumable sweeps: ``deepirl reproduce`` (docs/reproduce.md).

A preset lists independent cells (:mod:`.presets`); each cell is one fit scored on its training
world and 4 transfer worlds (:mod:`.cells`), stored atomically the moment it finishes (:mod:`.store`)
by a local or Ray executor (:mod:`.executors`); :mod:`.report` turns the stored cells into a tidy
table, figures and ``report.md``.
"""

from .cells import run_cell as run_cell
from .command import add_parser as add_parser
from .command import main as main
from .command import run as run
from .executors import LocalExecutor as LocalExecutor
from .executors import RayExecutor as RayExecutor
from .executors import run_sweep as run_sweep
from .presets import FULL as FULL
from .presets import PRESETS as PRESETS
from .presets import QUICK as QUICK
from .presets import Cell as Cell
from .presets import Preset as Preset
from .presets import Profile as Profile
from .presets import preset_cells as preset_cells
from .report import write_report as write_report
from .store import ResultStore as ResultStore
