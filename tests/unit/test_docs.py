"""The README and docs: every measured number is rendered from a committed results file, and
what a newcomer reads first stays short and free of history."""

import importlib.util
import json
import re
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _tool():
    spec = importlib.util.spec_from_file_location("results_tool", ROOT / "tools" / "results.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_rendered_table_equals_the_committed_results():
    tool = _tool()
    for name in tool.DOCUMENTS:
        text = (ROOT / name).read_text()
        assert tool.render_text(text, ROOT) == text, (
            f"{name} differs from the committed results: run `python tools/results.py render`")


def test_every_results_file_is_rendered_somewhere():
    tool = _tool()
    used = {m.group("name") for name in tool.DOCUMENTS
            for m in tool.BLOCK.finditer((ROOT / name).read_text())}
    for system in tool.SYSTEMS:
        assert f"{system}.prediction" in used
    assert "benchmarks.table" in used


def test_a_changed_number_in_a_results_file_changes_the_readme(tmp_path):
    tool = _tool()
    for folder in ("results", "benchmarks"):
        shutil.copytree(ROOT / folder, tmp_path / folder)
    shutil.copy(ROOT / "README.md", tmp_path / "README.md")
    path = tmp_path / "results" / "pendulum-quick.json"
    results = json.loads(path.read_text())
    results["prediction"]["hyperpm"]["error_mean"] = 0.123456
    path.write_text(json.dumps(results))
    assert "0.1235" not in (tmp_path / "README.md").read_text()
    assert tool.render(tmp_path) == ["README.md"]
    assert "0.1235" in (tmp_path / "README.md").read_text()
    assert tool.render(tmp_path, check=True) == []


def test_an_unknown_block_is_an_error():
    tool = _tool()
    with pytest.raises(tool.RenderError, match="unknown block 'nope'"):
        tool.render_text("<!-- render: nope -->\n<!-- /render -->", ROOT)


def test_the_readme_is_a_short_product_page():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 250
    first = "\n".join(lines[:80])
    assert "hypermpc reproduce pendulum --preset quick" in first
    assert 'pip install -c constraints.txt ".[dev]" && python -m pytest' in first


def test_no_commit_hash_or_private_citation_in_the_docs():
    files = [ROOT / "README.md", ROOT / "benchmarks" / "README.md",
             *sorted((ROOT / "docs").glob("*.md"))]
    hashes = [c[:7] for c in _commits()]
    for path in files:
        text = path.read_text()
        assert "SPEC §" not in text and "reference §" not in text, path
        found = [h for h in re.findall(r"\b[0-9a-f]{7,40}\b", text) if h[:7] in hashes]
        assert not found, f"{path}: commit hashes {found}"
    for path in (ROOT / "src").rglob("*.py"):
        text = path.read_text()
        assert "SPEC §" not in text and "reference §" not in text, path


def _commits() -> list[str]:
    import subprocess

    try:
        out = subprocess.run(["git", "-C", str(ROOT), "rev-list", "--all"], capture_output=True,
                             text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    return out.split()


def test_closed_loop_runs_over_seeds_are_recorded_and_rendered(tmp_path):
    tool = _tool()
    runs = tmp_path / "runs"
    for seed, costs in (("0", {"const_l": [4.0, 6.0], "hyperpm": [1.0, 3.0],
                               "hyperpm_long": [1.0, 1.0]}),
                        ("1", {"const_l": [8.0, 8.0], "hyperpm": [2.0, 2.0],
                               "hyperpm_long": [1.0, 1.0]})):
        for label, episode_costs in costs.items():
            name = label.removesuffix("_long")  # the folder names the controller
            folder = runs / f"seed_{seed}" / label
            folder.mkdir(parents=True)
            summary = {"cost_mean": sum(episode_costs) / 2, "success_rate": 1.0,
                       "solver_failure_rate": 0.5 if name == "hyperpm" else 0.0,
                       "n_episodes": 2}
            (folder / "control.json").write_text(json.dumps({
                "system": "toy", "task": "tracking", "controller": name,
                "settings": {"episode_s": 1.0}, "mpc": {name: summary},
                "episodes": [{"cost": c} for c in episode_costs]}))
    (tmp_path / "results").mkdir()
    path = tool.record_control(tmp_path, "toy-control-seeds", runs, "hypermpc control ...",
                               checkout=ROOT)
    assert json.loads(path.read_text())["controllers"]["hyperpm"]["1"]["costs"] == [2.0, 2.0]
    table = tool.tables(tmp_path)["control.toy-control-seeds"]()
    # hyperpm: seed means 2 and 2 -> 2 ± 0; relative to const_l 2/5 and 2/8 -> 0.325 ± 0.075
    assert "| `hyperpm` | 2 ± 0 | 0.325 ± 0.075 | 100 % | 50 % |" in table, table
    assert "| `const_l` | 6.5 ± 1.5 | 1.000 ± 0.000 |" in table, table
    assert "| `hyperpm_long` | 1 ± 0 |" in table, table  # a second run of one predictor
    assert "2 test paths of 1 s per controller and training seed (0, 1)" in table
    # another task: its success, and episodes from its initial conditions
    for f in runs.glob("seed_*/*/control.json"):
        f.write_text(f.read_text().replace('"tracking"', '"swingup"'))
    tool.record_control(tmp_path, "toy-control-seeds", runs, "hypermpc control ...",
                        checkout=ROOT)
    table = tool.tables(tmp_path)["control.toy-control-seeds"]()
    assert "| controller | cost | cost / `const_l`'s | success |" in table, table
    assert "2 episodes of 1 s from the task's initial conditions per controller" in table


def test_a_study_over_seeds_is_recorded_beside_the_defaults_and_rendered(tmp_path):
    tool = _tool()
    run = tmp_path / "run"
    run.mkdir()
    results = json.loads((ROOT / "results" / "drone-quick-seeds.json").read_text())
    results["prediction"]["hyperpm"]["error_mean"] = {"mean": 0.123456, "std": 0.001}
    (run / "results.json").write_text(json.dumps(results))
    (tmp_path / "results").mkdir()
    with pytest.raises(tool.RenderError, match="--seeds run"):
        tool.record(tmp_path, "drone", run, None, "reproduce ...", checkout=ROOT, study="x")
    path = tool.record(tmp_path, "drone", run, None, "reproduce ...", checkout=ROOT,
                       seeds=True, study="wider")
    assert path == tmp_path / "results" / "drone-wider-quick-seeds.json"
    table = tool.tables(tmp_path)["drone.seeds.wider"]()
    assert "| `hyperpm` | 0.1235 ± 0.001 |" in table, table
    assert "results/drone-wider-quick-seeds.json" in table
