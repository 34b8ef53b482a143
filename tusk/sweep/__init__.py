"""``tusk sweep``: a study over models, training settings, seeds, tunnel configs and controller
set-ups, on any executor, with a results cache so that an interrupted sweep resumes.

- :mod:`.spec`: the TOML spec, its cells, and the key of a cell's inputs;
- :mod:`.cells`: one cell as a task (train, evaluate, optionally track) on arrays;
- :mod:`.run`: the data per tunnel config, the tasks, the cache;
- :mod:`.table`, :mod:`.figures`: mean and spread over seeds; a figure per swept axis.
"""

from .run import run_sweep
from .spec import AXES, Cell, SweepSpec, cell_key, load_spec

__all__ = ["AXES", "Cell", "SweepSpec", "cell_key", "load_spec", "run_sweep"]
