"""Killed processes: a training killed at many points — inside checkpoint writes too —
always resumes, finishes, and ends exactly where the uninterrupted run ends; a killed
``reproduce`` driver takes its pool's workers with it, and ``--reuse-runs`` then gives the
uninterrupted run's numbers."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from hypermpc.systems.pendulum.data import generate_pendulum_data

EPOCHS = 6
CLI = "from hypermpc.cli import main; main()"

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


def test_kills_at_random_points_never_lose_the_run_or_change_its_result(tmp_path):
    data = generate_pendulum_data(tmp_path / "data", 12, seed=4, episode_s=1.0)
    reference = tmp_path / "reference"
    done = _train(data, reference, resume=False)
    assert done.returncode == 0, done.stderr
    run = tmp_path / "killed"
    # writes: config, the first "running" history, then per epoch best (if better), history,
    # resume; each child counts its own writes, so the kill points cover the first running
    # history, a best checkpoint and a resume state, before and after the rename, and the
    # later ones land in later epochs of the resumed run
    kills = [(2, "inside"), (3, "after"), (5, "inside"), (11, "after")]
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
    assert killed >= 3  # the kill points really interrupted the training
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


def _children(pid: int) -> list[int]:
    """Processes whose parent is ``pid`` (Linux /proc)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
def test_a_killed_driver_takes_its_pool_with_it_and_reuse_gives_the_same_numbers(
        tmp_path, toy_experiment):
    toy = f"{Path(__file__).resolve().parent.parent / 'toy_system.py'}:TOY"
    args = ["reproduce", toy, "--preset", "tiny", "--workers", "2"]
    reference = toy_experiment  # the same command, uninterrupted
    out = tmp_path / "killed"
    driver = subprocess.Popen([sys.executable, "-c", CLI, *args, "--out", str(out)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    workers = []
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:  # until a training job is under way in a worker
        workers = [p for p in _children(driver.pid)
                   if "spawn_main" in Path(f"/proc/{p}/cmdline").read_text(errors="replace")]
        if workers and any(json.loads(h.read_text())["status"] == "running"
                           for h in (out / "runs").glob("*/history.json")
                           if h.stat().st_size):
            break
        time.sleep(0.1)
    assert workers, "the pool never started"
    driver.kill()
    driver.wait()
    t0 = time.monotonic()
    while any(_alive(p) for p in workers) and time.monotonic() - t0 < 5:
        time.sleep(0.1)
    assert not any(_alive(p) for p in workers), "pool workers outlived their driver"
    resumed = subprocess.run([sys.executable, "-c", CLI, *args, "--out", str(out),
                              "--reuse-runs"], capture_output=True, text=True)
    assert resumed.returncode == 0, resumed.stderr
    a = json.loads((reference / "results.json").read_text())
    b = json.loads((out / "results.json").read_text())
    assert a["prediction"] == b["prediction"]
    outcomes = ("cost_mean", "success_rate", "solver_failure_rate")
    assert {c: [r[k] for k in outcomes] for c, r in a["mpc"].items()} == \
        {c: [r[k] for k in outcomes] for c, r in b["mpc"].items()}
