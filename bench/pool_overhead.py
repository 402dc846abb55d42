"""Benchmark: the CPU that rfca's embedded Dask pool burns while its workers wait on engines,
with Dask's default housekeeping against rfca's (executor.QUIET_DASK), alternated in one
invocation. Each worker runs a stand-in engine (`sleep`, then the completion marker) through
rfca.stages.launch.execute as a run does, so every CPU second counted (this process and its
worker processes, the stand-ins left out) is one taken from the engines on the same cores.

    .venv/bin/python bench/pool_overhead.py [--workers 2] [--seconds 30] [--rounds 2] [--json F]
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import psutil

from rfca import executor
from rfca.engines.base import COMPLETION_MARKER
from rfca.stages import launch

STAND_IN = {"sh", "sleep", "setpriv"}


def wait_on_engine(seconds: float, workdir: str) -> float:
    Path(workdir).mkdir(parents=True, exist_ok=True)
    return launch.execute(["sh", "-c", f"sleep {seconds:g}; echo {COMPLETION_MARKER}"],
                          Path(workdir), seconds + 60)


def pool_cpu_s() -> float:
    """CPU seconds so far of this process and its descendants, the stand-in engines left out."""
    me = psutil.Process()
    total = 0.0
    for proc in [me, *me.children(recursive=True)]:
        try:
            if proc.name() not in STAND_IN:
                times = proc.cpu_times()
                total += times.user + times.system
        except psutil.NoSuchProcess:
            pass
    return total


def one_round(config: dict, workers: int, seconds: float, root: Path) -> float:
    """Share of one core the pool used while its workers waited (CPU s per wall s)."""
    with executor.RunPool(workers=workers, dask_config=config) as pool:
        client = pool.client()
        client.wait_for_workers(workers)
        time.sleep(2)   # past the start-up
        cpu0, wall0 = pool_cpu_s(), time.monotonic()
        futures = [client.submit(wait_on_engine, seconds, str(root / f"w{k}"), pure=False)
                   for k in range(workers)]
        client.gather(futures)
        return (pool_cpu_s() - cpu0) / (time.monotonic() - wall0)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    root = Path(tempfile.mkdtemp(prefix="rfca-pool-"))
    configs = {"dask defaults": {}, "rfca": executor.QUIET_DASK}
    shares = {label: [] for label in configs}
    for k in range(args.rounds):
        for label, config in configs.items():
            shares[label].append(one_round(config, args.workers, args.seconds, root / f"{label}{k}"))
            print(f"round {k + 1}, {label}: {100 * shares[label][-1]:.1f}% of a core")
    mean = {label: sum(v) / len(v) for label, v in shares.items()}
    ratio = mean["rfca"] / mean["dask defaults"]
    print(f"pool overhead, {args.workers} workers waiting on engines: {100 * mean['dask defaults']:.1f}% "
          f"of a core with Dask's defaults, {100 * mean['rfca']:.1f}% with rfca's (ratio {ratio:.2f})")
    if args.json:
        Path(args.json).write_text(json.dumps({"workers": args.workers, "seconds": args.seconds,
                                               "core_share": shares, "ratio": ratio}, indent=1) + "\n")


if __name__ == "__main__":
    main()
