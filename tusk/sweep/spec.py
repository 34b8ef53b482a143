"""The sweep spec: a TOML file naming the cells of a study, validated before anything runs.

.. code-block:: toml

    [sweep]
    campaign = "paper"        # the campaign design the tunnel generates for each tunnel config
    quick = true              # its small version
    campaign_seed = 0
    track = false             # also track each cell's model in the virtual tunnel
    track_s = 10.0            # track the first S seconds of each set-up (default all)

    [grid]                    # every combination of these lists is a cell
    model = ["affine-sym"]    # model names (tusk train --model)
    training = ["default", "short"]   # names of [training.NAME] tables ("default": TrainConfig())
    seed = [0, 1, 2]          # training seeds: the table gives mean and spread over them
    tunnel = ["paper"]        # tunnel presets or config JSON files (paths relative to the spec)
    controller = ["box.toml"] # controller set-up files (tusk controller init); with track

    [training.short]          # TrainConfig fields (tusk.learning.TrainConfig)
    max_epochs = 30

    [[cell]]                  # listed cells, beside or instead of the grid; axes left out take
    model = "affine"          # their default (affine-sym, default, 0, paper, none)
    seed = 7

A cell's inputs (each axis's value resolved: the whole training config, the whole tunnel config,
the whole controller set-up) are its identity: :func:`cell_key` hashes them, so a rerun finds
the cells already done whatever their order in the spec.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
from dataclasses import dataclass
from pathlib import Path

from ..errors import ConfigError, TuskError

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

AXES = ("model", "training", "tunnel", "controller", "seed")
DEFAULTS = {"model": "affine-sym", "training": "default", "tunnel": "paper", "controller": None}
SWEEP_KEYS = ("campaign", "quick", "campaign_seed", "track", "track_s")
TABLES = ("sweep", "grid", "cell", "training")
DEFAULT_TRAINING = "default"


@dataclass(frozen=True)
class Cell:
    """One cell: a value per axis (``controller``: a resolved file path or None)."""

    model: str
    training: str
    tunnel: str
    controller: str | None
    seed: int

    def label(self, axes=AXES) -> str:
        return ", ".join(f"{a} {getattr(self, a)}" for a in axes)


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep spec; ``cells`` in spec order (grid first), without duplicates."""

    path: Path
    cells: tuple[Cell, ...]
    training: dict  # name -> TrainConfig
    campaign: str = "paper"
    quick: bool = True
    campaign_seed: int = 0
    track: bool = False
    track_s: float | None = None

    @property
    def swept(self) -> list[str]:
        """Axes with more than one value among the cells, seed last if swept."""
        return [a for a in AXES if len({getattr(c, a) for c in self.cells}) > 1]

    def data_inputs(self, tunnel: str) -> dict:
        """What the campaign and calibration of a tunnel config depend on."""
        from .. import __version__
        from ..tunnel import TunnelConfig

        return {
            "tusk": __version__,
            "campaign": self.campaign,
            "quick": self.quick,
            "campaign_seed": self.campaign_seed,
            "tunnel": TunnelConfig.coerce(tunnel).to_dict(),
        }

    def cell_inputs(self, cell: Cell) -> dict:
        """Everything a cell's results depend on (JSON-ready)."""
        inputs = {
            "data": self.data_inputs(cell.tunnel),
            "model": cell.model,
            "training": self.training[cell.training].to_dict(),
            "seed": cell.seed,
            "track": None,
        }
        if self.track:
            controller = controller_setup(cell.controller)
            target_file = None
            if controller.target_rule == "file":
                target_file = hashlib.sha256(controller.target_path().read_bytes()).hexdigest()
            inputs["track"] = {
                "track_s": self.track_s,
                "controller": controller.to_dict(),
                "target_file": target_file,
            }
        return inputs


def controller_setup(path: str | None):
    """The cell's controller set-up: its file, or the default :class:`ControllerSetup`."""
    from ..controller import ControllerSetup

    return ControllerSetup() if path is None else ControllerSetup.from_toml(path)


def digest(inputs: dict) -> str:
    """A short stable hash of JSON-ready inputs."""
    text = json.dumps(inputs, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def cell_key(spec: SweepSpec, cell: Cell) -> str:
    return digest(spec.cell_inputs(cell))


def _fail(path: Path, key: str, problem: str) -> ConfigError:
    return ConfigError(f"{path}: {key}", problem)


def _unknown(path: Path, where: str, table: dict, known) -> None:
    extra = sorted(set(table) - set(known))
    if extra:
        raise _fail(
            path,
            f"{where}{extra[0]}",
            f"unknown key; {where.rstrip('.') or 'the spec'} takes {', '.join(known)}",
        )


def load_spec(path) -> SweepSpec:
    """Read and check a sweep spec (see the module docstring).

    Raises
    ------
    ConfigError
        An unreadable file, an unknown key, a value of the wrong kind, an empty grid, a model,
        training, tunnel or controller that does not exist.
    """
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise _fail(path, "file", "no such sweep spec") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise _fail(path, "file", f"not valid TOML: {exc}") from None
    _unknown(path, "", raw, TABLES)
    head = raw.get("sweep", {})
    _unknown(path, "sweep.", head, SWEEP_KEYS)
    training = _trainings(path, raw.get("training", {}))
    options = _sweep_options(path, head)
    cells = _grid_cells(path, raw.get("grid")) + _listed_cells(path, raw.get("cell", []))
    if not cells:
        raise _fail(
            path,
            "grid",
            "the sweep has no cells: give [grid] lists (each with at least one value) or "
            "[[cell]] tables",
        )
    cells = [_checked(path, c, training, options["track"]) for c in dict.fromkeys(cells)]
    return SweepSpec(path=path, cells=tuple(cells), training=training, **options)


def _sweep_options(path: Path, head: dict) -> dict:
    from ..tunnel.campaign import CAMPAIGNS

    out = {
        "campaign": head.get("campaign", "paper"),
        "quick": head.get("quick", True),
        "campaign_seed": head.get("campaign_seed", 0),
        "track": head.get("track", False),
        "track_s": head.get("track_s"),
    }
    if out["campaign"] not in CAMPAIGNS:
        raise _fail(path, "sweep.campaign", f"unknown campaign; campaigns are {list(CAMPAIGNS)}")
    for key in ("quick", "track"):
        if not isinstance(out[key], bool):
            raise _fail(path, f"sweep.{key}", f"must be true or false, got {out[key]!r}")
    if not isinstance(out["campaign_seed"], int) or isinstance(out["campaign_seed"], bool):
        raise _fail(path, "sweep.campaign_seed", "must be an integer")
    if out["track_s"] is not None and not (
        isinstance(out["track_s"], (int, float)) and out["track_s"] > 0
    ):
        raise _fail(path, "sweep.track_s", f"must be a positive number, got {out['track_s']!r}")
    return out


def _trainings(path: Path, tables: dict) -> dict:
    from ..learning import TrainConfig

    fields = [f.name for f in dataclasses.fields(TrainConfig)]
    out = {}
    for name, table in {DEFAULT_TRAINING: {}, **tables}.items():
        if not isinstance(table, dict):
            raise _fail(path, f"training.{name}", "must be a table of TrainConfig fields")
        _unknown(path, f"training.{name}.", table, fields)
        try:
            out[name] = TrainConfig(**table)
        except (TuskError, TypeError, ValueError) as exc:
            raise _fail(path, f"training.{name}", str(exc)) from None
    return out


def _grid_cells(path: Path, grid: dict | None) -> list[Cell]:
    if grid is None:
        return []
    _unknown(path, "grid.", grid, AXES)
    lists = {}
    for axis in AXES:
        values = grid.get(axis, [DEFAULTS.get(axis, 0)])
        if not isinstance(values, list):
            raise _fail(path, f"grid.{axis}", f"must be a list, got {values!r}")
        if not values:
            raise _fail(path, f"grid.{axis}", "is empty: the grid has no cells (give a value)")
        lists[axis] = [_resolve(path, f"grid.{axis}", axis, v) for v in values]
    return [Cell(*combo) for combo in itertools.product(*(lists[a] for a in AXES))]


def _listed_cells(path: Path, tables) -> list[Cell]:
    if not isinstance(tables, list):
        raise _fail(path, "cell", "must be an array of tables ([[cell]])")
    cells = []
    for i, table in enumerate(tables):
        where = f"cell[{i}]."
        _unknown(path, where, table, AXES)
        values = {a: table.get(a, DEFAULTS.get(a, 0)) for a in AXES}
        cells.append(Cell(**{a: _resolve(path, where + a, a, v) for a, v in values.items()}))
    return cells


def _resolve(path: Path, key: str, axis: str, value):
    """An axis value checked for its kind; file paths resolved against the spec's folder."""
    if axis == "seed":
        if not isinstance(value, int) or isinstance(value, bool) or value < 0:
            raise _fail(path, key, f"a seed must be a non-negative integer, got {value!r}")
        return value
    if axis == "controller" and value is None:
        return None
    if not isinstance(value, str) or not value:
        raise _fail(path, key, f"must be a name or a file path, got {value!r}")
    if axis == "controller" or (axis == "tunnel" and value.endswith(".json")):
        return str((path.parent / value).resolve())
    return value


def _checked(path: Path, cell: Cell, training: dict, track: bool) -> Cell:
    from ..learning import MODEL_NAMES
    from ..tunnel import TunnelConfig

    if cell.model not in MODEL_NAMES:
        raise _fail(path, "model", f"unknown model {cell.model!r}; models are {MODEL_NAMES}")
    if cell.training not in training:
        raise _fail(
            path,
            "training",
            f"no [training.{cell.training}] table; trainings are {list(training)}",
        )
    try:
        TunnelConfig.coerce(cell.tunnel)
    except TuskError as exc:
        raise _fail(path, "tunnel", f"{cell.tunnel}: {exc}") from None
    if cell.controller is not None:
        if not track:
            raise _fail(
                path, "controller", "controller set-ups apply to tracking: set sweep.track = true"
            )
        if not Path(cell.controller).is_file():
            raise _fail(path, "controller", f"{cell.controller}: no such controller set-up file")
        controller_setup(cell.controller)  # its own errors name its file, key and fix
    return cell
