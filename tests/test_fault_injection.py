"""A training process killed at many points — inside checkpoint writes too — always resumes,
finishes, and ends exactly where the uninterrupted run ends."""

import json
import os
import signal
import subprocess
import sys
import textwrap

import pytest

from hypermpc.systems.pendulum.data import generate_pendulum_data

EPOCHS = 6

# Runs `hypermpc train` in a child process whose N-th atomic write is killed with SIGKILL,
# either after the temporary file is written and before it is renamed into place ("inside")
# or right after the rename ("after").
CHILD = textwrap.dedent("""
    import os, signal, sys
    import hypermpc._io as io

    kill_at, where = int(sys.argv[1]), sys.argv[2]
    calls = [0]
    original_replace = os.replace

    def replace(src, dst):
        calls[0] += 1
        if calls[0] == kill_at and where == "inside":
            os.kill(os.getpid(), signal.SIGKILL)
        original_replace(src, dst)
        if calls[0] == kill_at and where == "after":
            os.kill(os.getpid(), signal.SIGKILL)

    io.os.replace = replace
    from hypermpc.cli import main
    main(sys.argv[3:])
""")


def _train(data, run, kill_at=0, where="inside", resume=True):
    args = ["train", "pendulum", "--model", "hyperpm", "--data", str(data), "--out", str(run),
            "--preset", "tiny", "--epochs", str(EPOCHS)] + (["--resume"] if resume else [])
    return subprocess.run([sys.executable, "-c", CHILD, str(kill_at), where, *args],
                          capture_output=True, text=True, env={**os.environ, "CI": "false"})


@pytest.mark.slow
def test_kills_at_random_points_never_lose_the_run_or_change_its_result(tmp_path):
    data = generate_pendulum_data(tmp_path / "data", 12, seed=4, episode_s=1.0)
    reference = tmp_path / "reference"
    done = _train(data, reference, resume=False)
    assert done.returncode == 0, done.stderr
    run = tmp_path / "killed"
    # writes: config, the first "running" history, then per epoch best (if better), history,
    # resume; the kill points cover each kind, before and after the rename
    kills = [(2, "inside"), (3, "after"), (5, "inside"), (8, "after"), (11, "inside"),
             (13, "inside")]
    killed = 0
    for kill_at, where in kills:
        result = _train(data, run, kill_at, where)
        if result.returncode == -signal.SIGKILL:
            killed += 1
            history = run / "history.json"
            if history.exists():  # never a torn file: every write is atomic
                status = json.loads(history.read_text())["status"]
                assert status in ("running", "completed"), status
        else:
            assert result.returncode == 0, result.stderr
    assert killed >= 4  # the kill points really interrupted the training
    final = _train(data, run)
    assert final.returncode == 0, final.stderr
    a = json.loads((reference / "history.json").read_text())
    b = json.loads((run / "history.json").read_text())
    assert b["status"] == "completed" and len(b["history"]) == EPOCHS
    strip = [{k: v for k, v in r.items() if k != "elapsed_s"} for r in a["history"]]
    assert strip == [{k: v for k, v in r.items() if k != "elapsed_s"} for r in b["history"]]
    assert (a["best_epoch"], a["best_val_error"]) == (b["best_epoch"], b["best_val_error"])
    assert (reference / "best.eqx").read_bytes() == (run / "best.eqx").read_bytes()
    assert not list(run.glob(".*.tmp"))  # no temporary file left behind
