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
