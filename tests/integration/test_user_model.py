"""A user's own model end to end: a file defining it, logs with a schema, train, evaluate,
reload in another process — the README's "Adding your own dynamics model" path."""

import json
import subprocess
import sys
import textwrap

import numpy as np
import pandas as pd
from click.testing import CliRunner

from hypermpc.cli import main

CART_PY = textwrap.dedent('''
    from hypermpc.models import DynamicsModel, Parameter, Variable

    def cart(ops, x, u, theta):
        mass, drag = theta[0], theta[1]
        return ops.stack([x[1], (u[0] - drag * x[1] * ops.abs(x[1])) / mass])

    CART = DynamicsModel(
        name="cart",
        states=(Variable("p", "m"), Variable("v", "m/s")),
        controls=(Variable("force", "N"),),
        parameters=(Parameter("mass", "kg", 2.0, positive=True),
                    Parameter("drag", "kg/m", 0.1, positive=True),
                    Parameter("offset", "N", 0.0, learnable=False)),
        dynamics=cart,
    )
''')


def _logs(folder, n_episodes=8, n=200, dt=0.01, seed=0):
    """Episodes of a cart whose mass changes from run to run (what the model cannot see)."""
    rng = np.random.default_rng(seed)
    for k in range(n_episodes):
        mass, drag = rng.uniform(1.5, 3.0), 0.3
        force = np.repeat(rng.uniform(-2, 2, n // 20), 20)
        p, v = np.zeros(n), np.zeros(n)
        for i in range(n - 1):
            a = (force[i] - drag * v[i] * abs(v[i])) / mass
            v[i + 1] = v[i] + dt * a
            p[i + 1] = p[i] + dt * v[i]
        pd.DataFrame({"time": np.arange(n) * dt, "position": p, "speed": v,
                      "push": force}).to_csv(folder / f"run_{k}.csv", index=False)
    schema = {"model": "cart", "sample_time": dt, "time_column": "time",
              "states": {"p": "position", "v": "speed"}, "controls": {"force": "push"},
              "files": ["run_*.csv"], "units": {"p": "m", "v": "m/s", "force": "N"}}
    (folder / "schema.json").write_text(json.dumps(schema))
    return folder


def test_a_model_defined_in_a_file_trains_evaluates_and_reloads(tmp_path):
    (tmp_path / "my_model.py").write_text(CART_PY)
    (tmp_path / "logs").mkdir()
    logs = _logs(tmp_path / "logs")
    system = f"{tmp_path / 'my_model.py'}:CART"
    runner = CliRunner()
    const, hyper = tmp_path / "runs" / "const_l", tmp_path / "runs" / "hyperpm"
    for name, out, extra in (("const_l", const, []), ("hyperpm", hyper, ["--init", str(const)])):
        result = runner.invoke(main, ["train", system, "--model", name, "--data", str(logs),
                                      "--out", str(out), "--preset", "tiny", *extra])
        assert result.exit_code == 0, result.output
    config = json.loads((hyper / "config.json").read_text())
    assert config["model"] == "cart" and config["model_source"] == system
    result = runner.invoke(main, ["evaluate", "--data", str(logs), str(const), str(hyper)])
    assert result.exit_code == 0, result.output
    assert "`const_l`" in result.output and "`hyperpm`" in result.output
    # a fresh interpreter that never imported the file reloads the run from its reference
    code = (f"from hypermpc.training.checkpoint import load_run\n"
            f"p, c = load_run({str(hyper)!r})\n"
            f"print(type(p).__name__, c.model, p.model.parameter_names)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split()[:2] == ["HyperPMPredictor", "cart"]
