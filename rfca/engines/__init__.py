"""Engine modules: one per DEM engine, each holding all of that engine's knowledge."""
from __future__ import annotations

from .. import validate
from .base import Engine
from .liggghts import Liggghts
from .yade import Yade

ENGINES: dict[str, type] = {"yade": Yade, "liggghts": Liggghts}


def get_engine(name: str) -> Engine:
    validate.choice("engine", name, ENGINES)
    return ENGINES[name]()
