"""Every real tiny run the engine tests need, run once per session, two at a time, on one
specimen per H built once (a specimen cache)."""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from rfca import runner, specimen
from rfca.engines import get_engine
from rfca.materials import ModelOptions
from rfca.runspec import LoadingSpec, RunSpec
from rfca.stages.specimen import cached_specimen

SPEC = specimen.profile("tiny").specimen(0.3, seed=1)
BASE_RATE = LoadingSpec(test="uct").strain_rate_per_s
FAST = {"density_scaling": 2.0, "fast_rate_factor": 2.0}


def _tiny(h: float, loading: LoadingSpec) -> RunSpec:
    return RunSpec(specimen=specimen.profile("tiny").specimen(h, seed=1), loading=loading)


RELEASED_POROSITY = 0.13
RUNS = {
    "uct": RunSpec(specimen=SPEC, loading=LoadingSpec(test="uct")),
    "uct_no_vtk": RunSpec(specimen=SPEC, loading=LoadingSpec(test="uct", vtk_every=0)),
    "uct_half_rate": RunSpec(specimen=SPEC, loading=LoadingSpec(test="uct",
                                                                strain_rate_per_s=BASE_RATE / 2)),
    # fewer steps: density scaling and a fast start, and the same at half the rate
    "uct_fast": RunSpec(specimen=SPEC, loading=LoadingSpec(test="uct", **FAST)),
    "uct_fast_half_rate": RunSpec(specimen=SPEC, loading=LoadingSpec(
        test="uct", strain_rate_per_s=BASE_RATE / 2, **FAST)),
    "uct_fast_late_switch": RunSpec(specimen=SPEC, loading=LoadingSpec(
        test="uct", **(FAST | {"fast_rate_until_broken": 0.02}))),
    # a Mohr-Coulomb envelope's three confining stresses, with the certified fewer steps: the fit
    # is the analysis under test, not the loading rate; the 0.2 MPa one is also the triaxial test
    # whose confinement, gauge and breaks are checked
    **{f"triaxial_fast_{s3:g}": RunSpec(specimen=SPEC, loading=LoadingSpec(
        test="triaxial", sigma3_MPa=s3, **FAST)) for s3 in (0.0, 0.2, 0.4)},
    "tension": RunSpec(specimen=SPEC, loading=LoadingSpec(test="tension")),
    # at 2 MPa the deviator dips by more than 1% at the first breaks (about 0.5% strain), long
    # before the peak (it hardens to 6.8 MPa at 4.5% strain): capped at 1.2%, past the first dip
    # and the half-sigma3 guard, for its cost
    "triaxial_2_stop_at_1pct": RunSpec(specimen=SPEC, loading=LoadingSpec(
        test="triaxial", sigma3_MPa=2.0, post_peak_drop=0.01, vtk_every=0,
        max_axial_strain=0.012)),
    "uct_H0.1": _tiny(0.1, LoadingSpec(test="uct")),
    "uct_H0.7": _tiny(0.7, LoadingSpec(test="uct")),
    # PFC's parallel bond on the same specimen
    "uct_parallel": RunSpec(specimen=SPEC, options=ModelOptions(bond_model="parallel"),
                            loading=LoadingSpec(test="uct")),
    # the same packing compressed to porosity 0.13 (it jams at about 0.17), its contacts released
    "uct_released": RunSpec(specimen=SPEC, options=ModelOptions(
        bond_model="parallel", contact_release=True, genesis_porosity=RELEASED_POROSITY),
        loading=LoadingSpec(test="uct")),
}


@pytest.fixture(scope="session")
def runs(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("yade_runs")
    cache, engine = root / "specimens", get_engine("yade")
    with ThreadPoolExecutor(max_workers=2) as pool:   # the three packings first, two at a time
        list(pool.map(lambda name: cached_specimen(RUNS[name], engine, engine.profile(), cache),
                      ("uct", "uct_H0.1", "uct_H0.7")))
        futures = [pool.submit(runner.run, spec, root / name, specimen_cache=cache)
                   for name, spec in RUNS.items()]
        for future in futures:
            future.result()
    return {name: root / name for name in RUNS}
