"""--reuse-runs keeps a finished run only when every training setting is the same."""

import json
from dataclasses import asdict, replace

from hypermpc.reproduce import completed_run
from hypermpc.systems.registry import get_system


def _fake_run(path, spec, train, preset="tiny"):
    path.mkdir()
    (path / "config.json").write_text(json.dumps(
        {"predictor": spec.to_dict(), "preset": preset, "train": asdict(train)}))
    (path / "history.json").write_text(json.dumps(
        {"stopped": "completed", "best_val_error": 0.5, "best_epoch": 1}))
    (path / "best.eqx").write_bytes(b"")


def test_reuse_requires_the_same_spec_preset_seed_and_schedule(tmp_path):
    preset = get_system("pendulum").preset("tiny")
    spec, train = preset.spec("hyperpm"), preset.train_config("hyperpm", seed=0)
    _fake_run(tmp_path / "run", spec, train)
    run = tmp_path / "run"
    assert completed_run(run, spec, "tiny", 0, train) == {"best_val_error": 0.5,
                                                          "best_epoch": 1}
    assert completed_run(run, spec, "tiny", 0, replace(train, epochs=train.epochs + 1)) is None
    assert completed_run(run, spec, "tiny", 1, replace(train, seed=1)) is None
    assert completed_run(run, spec, "quick", 0, train) is None
    assert completed_run(run, replace(spec, n_reg=spec.n_reg + 1), "tiny", 0, train) is None
    assert completed_run(tmp_path / "missing", spec, "tiny", 0, train) is None
