"""The run commands' shared entry (`experiments.cli.run`): each failure is one line and a status."""

import argparse

import pytest

from experiments import cli


def _args():
    return argparse.Namespace(distributed=False)


def _raise(exc):
    def job():
        raise exc

    return job


@pytest.mark.parametrize(
    "exc, status",
    [(KeyboardInterrupt(), 130), (ValueError("unchanged"), None)],
)
def test_run_statuses(exc, status, capsys):
    if status is None:  # anything else is a bug: it propagates with its traceback
        with pytest.raises(ValueError, match="unchanged"):
            cli.run(_args(), _raise(exc))
        return
    assert cli.run(_args(), _raise(exc)) == status
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "rerun the same command" in err[0]


def test_run_config_error_is_one_line(capsys):
    assert cli.run(_args(), _raise(cli.ConfigError("bad key 'x'"))) == 2
    assert capsys.readouterr().err.strip() == "error: bad key 'x'"


def test_run_success_is_zero():
    assert cli.run(_args(), lambda: None) == 0


def _status(fn, argv):
    try:
        return fn(argv)
    except SystemExit as e:  # argparse's usage errors exit
        return e.code


def _mains():
    from experiments import (
        benchmark,
        evaluate,
        export,
        make_encoder,
        make_episodes,
        summarise_frozen,
        sweep,
        train,
    )
    from experiments.reproduce import report, stages
    from neonav_jax import evaluate as random_walk
    from neonav_jax.scenes import __main__ as scenes

    return {
        "train": train.main,
        "evaluate": evaluate.main,
        "make_encoder": make_encoder.main,
        "make_episodes": make_episodes.main,
        "neonav_jax.evaluate": random_walk.main,
        "neonav_jax.scenes": scenes.main,
        "sweep": sweep.main,
        "export": export.main,
        "summarise_frozen": summarise_frozen.main,
        "benchmark": benchmark.main,
        "reproduce": report.main,
        "reproduce run": stages.main,
    }


@pytest.mark.parametrize("name", list(_mains()))
def test_every_command_answers_a_bad_flag_in_one_line(name, capsys):
    assert _status(_mains()[name], ["--no-such-flag"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "--help" in err[0], err


def test_a_config_that_does_not_run_is_one_line(tmp_path, capsys):
    from experiments import train

    bad = tmp_path / "bad.py"
    bad.write_text("def get_config(:\n    pass\n")
    assert train.main(["--config", str(bad), "--workdir", str(tmp_path / "w")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "fails to load: SyntaxError" in err[0], err
    assert not (tmp_path / "w").exists()


def test_summarise_frozen_names_a_missing_folder(tmp_path, capsys):
    from experiments import summarise_frozen

    assert summarise_frozen.main([str(tmp_path / "nope")]) == 2
    assert capsys.readouterr().err.strip() == f"error: {tmp_path / 'nope'} is not a folder"
