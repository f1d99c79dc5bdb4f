"""What the command line does with an exception: a user error is one line, anything else is
a bug in hypermpc that keeps its traceback and says where to report it."""

import subprocess
import sys
import textwrap
import traceback

import pytest
from click.testing import CliRunner

import hypermpc
from hypermpc.cli import main
from hypermpc.errors import ConfigError

# a shape bug deep inside the pipeline, where the CLI used to print any ValueError as one line
SHAPE_BUG = "operands could not be broadcast together with shapes (2,) (3,)"


def _break_evaluate(monkeypatch, error):
    import hypermpc.experiment.pipeline as pipeline

    def evaluate_runs(*args, **kwargs):
        raise error

    monkeypatch.setattr(pipeline, "evaluate_runs", evaluate_runs)


def test_an_internal_error_keeps_its_traceback_and_says_where_to_report(tmp_path):
    # a real process: what the user's terminal shows
    code = textwrap.dedent(f"""
        import hypermpc.experiment.pipeline as pipeline

        def evaluate_runs(*args, **kwargs):
            raise ValueError({SHAPE_BUG!r})

        pipeline.evaluate_runs = evaluate_runs
        from hypermpc.cli import main
        main(["evaluate", "--data", {str(tmp_path)!r}, {str(tmp_path)!r}])
    """)
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 1, result.stderr
    lines = result.stderr.strip().splitlines()
    assert lines[0] == "Traceback (most recent call last):", result.stderr
    assert 'in evaluate_runs' in result.stderr and f"ValueError: {SHAPE_BUG}" in lines
    assert lines[-1].startswith(f"This is a bug in hypermpc {hypermpc.__version__}")
    assert "issue tracker" in lines[-1]
    assert not any(line.startswith("error:") for line in lines)


def test_an_in_process_caller_gets_the_exception_itself(monkeypatch, tmp_path):
    error = ValueError(SHAPE_BUG)
    _break_evaluate(monkeypatch, error)
    result = CliRunner().invoke(main, ["evaluate", "--data", str(tmp_path), str(tmp_path)])
    assert result.exit_code == 1 and result.exception is error
    shown = "".join(traceback.format_exception(result.exception))
    assert shown.rstrip().endswith("the command and the traceback above.")


@pytest.mark.parametrize("how", ["a run directory that is not one", "a ConfigError raised"])
def test_a_user_error_is_one_line_without_traceback(monkeypatch, tmp_path, how):
    if how == "a ConfigError raised":  # the class decides, not where it is raised
        _break_evaluate(monkeypatch, ConfigError("--reference x: not among the runs []"))
    result = CliRunner().invoke(main, ["evaluate", "--data", str(tmp_path), str(tmp_path)])
    assert result.exit_code == 2 and isinstance(result.exception, SystemExit)
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.output
    assert "Traceback" not in result.output and "bug in hypermpc" not in result.output
