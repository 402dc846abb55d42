"""The golden decks: what rfca renders for fixed tiny specs. Regenerate with
``python -m tests.golden`` after an intended template change, and review the diff."""
from __future__ import annotations

from pathlib import Path

from rfca import specimen
from rfca.engines.yade import Yade
from rfca.materials import Material, ModelOptions
from rfca.runspec import LoadingSpec, RunSpec

GOLDEN = Path(__file__).parent / "data" / "golden"


def golden_runs() -> dict[str, RunSpec]:
    spec = specimen.profile("tiny").specimen(0.3, seed=1)
    return {
        "uct": RunSpec(specimen=spec, loading=LoadingSpec(test="uct")),
        "triaxial": RunSpec(specimen=spec, loading=LoadingSpec(test="triaxial", sigma3_MPa=0.2)),
        "tension": RunSpec(specimen=spec, loading=LoadingSpec(test="tension")),
    }


def rendered() -> dict[str, str]:
    """File name -> deck text, for the specimen deck and the three test decks."""
    engine = Yade()
    runs = golden_runs()
    spec = runs["uct"].specimen
    decks = {"specimen.py": engine.specimen_inputs(spec, Material(), ModelOptions(),
                                                   specimen.loose_layers(spec))["specimen.py"]}
    for run in runs.values():
        decks.update(engine.test_inputs(run))
    return decks


if __name__ == "__main__":
    GOLDEN.mkdir(parents=True, exist_ok=True)
    for name, text in rendered().items():
        (GOLDEN / name).write_text(text)
        print(f"wrote {GOLDEN / name}")
