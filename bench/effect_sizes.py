"""Benchmark: what each library effect does to one UCT, on one packing, in one invocation: the
base run and one run per effect at a value inside its plausible range, all on the same cached
specimen (ratios to the base run; a single packing, so differences below a run's seed-to-seed
scatter, 13-16% for a UCT peak, are not findings). The base takes `--option KEY=VALUE` as
`rfca run` does: the default parallel bond needs `--option contact_release=true` for density by
H (a compression before bonding); `--option bond_model=cohesive` is YADE's own bond.

    .venv/bin/python bench/effect_sizes.py [--profile tiny] [-H 0.7] [--seed 1] [--workers 2]
                                           [--option contact_release=true]
"""
from __future__ import annotations

import argparse
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from rfca import effects, runner, specimen
from rfca.cli import model_options
from rfca.engines import get_engine
from rfca.runspec import LoadingSpec, RunSpec
from rfca.stages.specimen import cached_specimen

VALUES = {"platen_friction": 25.0, "rolling_resistance": 0.3, "fine_stiffness": 2.0,
          "binder_dilution": 1.0, "bond_strength_scatter": 3.0, "fine_bond_strength": 2.0,
          "density_by_H": -0.1}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--profile", default="tiny")
    parser.add_argument("-H", type=float, default=0.7)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                        help="a model option of the base (repeatable)")
    args = parser.parse_args()
    base_options = model_options(args.option)
    spec = specimen.profile(args.profile).specimen(args.H, seed=args.seed)
    out = Path(tempfile.mkdtemp(prefix="rfca-effect-sizes-"))
    cases = {"base": RunSpec(specimen=spec, loading=LoadingSpec(test="uct"), options=base_options)}
    for name, value in VALUES.items():
        cases[name] = RunSpec(specimen=spec, loading=LoadingSpec(test="uct"),
                              options=effects.effect(name).options(value, base_options))
    engine = get_engine("yade")
    cached_specimen(cases["base"], engine, engine.profile(), out / "specimens")
    with ThreadPoolExecutor(args.workers) as pool:
        results = dict(zip(cases, pool.map(
            lambda item: runner.run(item[1], out / item[0], specimen_cache=out / "specimens"),
            cases.items())))
    base = results["base"]
    print(f"{args.profile}, H = {args.H:g}, seed {args.seed}, base options {args.option}: UCT on "
          f"one packing ({out})")
    print("| effect | value | peak (MPa) | peak / base | E (MPa) | E / base | porosity | bonds |")
    print("|---|---|---|---|---|---|---|---|")
    for name, r in results.items():
        e = effects.BY_NAME.get(name)
        value = "off" if e is None else f"{e.key} = {VALUES[name]:g}"
        print(f"| {name} | {value} | {r['peak_MPa']:.3f} | {r['peak_MPa'] / base['peak_MPa']:.2f} "
              f"| {r['E_MPa']:.0f} | {r['E_MPa'] / base['E_MPa']:.2f} | {r['porosity']:.3f} "
              f"| {r['n_bonds_initial']} |")


if __name__ == "__main__":
    main()
