"""Run every benchmark; the last printed line is one JSON object with all figures.

Usage: ``python benchmarks/run.py [--json FILE]`` from the repository root (or anywhere).
``--json`` also writes the figures with the machine, the versions, the commit and the date
(``benchmarks/results.json`` is that file, committed; ``python tools/results.py render``
renders the table of ``benchmarks/README.md`` from it).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import datagen  # noqa: E402
import drone_datagen  # noqa: E402
import drone_mpc  # noqa: E402
import inference  # noqa: E402
import mpc  # noqa: E402
import racing_mpc  # noqa: E402
import swingup_mpc  # noqa: E402
import train_step  # noqa: E402
from _common import write_results  # noqa: E402

MODULES = (("train_step", train_step), ("inference", inference), ("datagen", datagen),
           ("mpc", mpc), ("swingup_mpc", swingup_mpc), ("drone_datagen", drone_datagen),
           ("drone_mpc", drone_mpc), ("racing_mpc", racing_mpc))


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = parser.parse_args(argv)
    results = {"machine": platform.processor() or platform.machine()}
    for name, module in MODULES:
        figures = module.run()
        print(f"{name}: " + ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                                      for k, v in figures.items()), flush=True)
        clashes = [k for k in figures if k in results and results[k] != figures[k]]
        if clashes:  # one name, two figures: the table would show the later one for both
            raise RuntimeError(f"benchmarks/{name}.py reports {clashes}, which an earlier "
                               "benchmark reports with another value: give them distinct names")
        results.update(figures)
    if args.json is not None:
        write_results(args.json, results)
    print(json.dumps(results))
    return results


if __name__ == "__main__":
    main()
