"""Run every benchmark; the last printed line is one JSON object with all figures.

Usage: ``python benchmarks/run.py`` from the repository root (or anywhere).
"""

from __future__ import annotations

import json
import platform
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import datagen  # noqa: E402
import drone_datagen  # noqa: E402
import drone_mpc  # noqa: E402
import inference  # noqa: E402
import mpc  # noqa: E402
import swingup_mpc  # noqa: E402
import train_step  # noqa: E402


def main() -> dict:
    results = {"machine": platform.processor() or platform.machine()}
    for name, module in (("train_step", train_step), ("inference", inference),
                         ("datagen", datagen), ("mpc", mpc), ("swingup_mpc", swingup_mpc),
                         ("drone_datagen", drone_datagen), ("drone_mpc", drone_mpc)):
        figures = module.run()
        print(f"{name}: " + ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                                      for k, v in figures.items()), flush=True)
        results.update(figures)
    print(json.dumps(results))
    return results


if __name__ == "__main__":
    main()
