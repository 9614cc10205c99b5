"""One log: library modules log to their package's logger, command lines show it on the console
(core.log.setup_console), with the text the prints they replaced had."""
from __future__ import annotations

import logging

import pytest

from core.log import CONSOLE, PACKAGES, setup_console


@pytest.fixture
def console():
    yield
    for name in PACKAGES:  # leave no handler behind for the next test file
        logger = logging.getLogger(name)
        for h in [h for h in logger.handlers if h.name == CONSOLE]:
            logger.removeHandler(h)
        logger.setLevel(logging.NOTSET)


def test_library_records_reach_the_console_once_as_bare_lines(console, capsys):
    setup_console()
    setup_console()  # a second command in the same process: still one line per record
    logging.getLogger("core.train.diffusion").info("[diffusion] train: latents from the cache X")
    logging.getLogger("blender_ops.batch").warning("  warning: juggles: not in the training data")
    logging.getLogger("core.models").debug("not shown at INFO")
    out = capsys.readouterr()
    assert out.out == "[diffusion] train: latents from the cache X\n  warning: juggles: not in the training data\n"
    assert out.err == ""
    setup_console("stderr")
    logging.getLogger("core.eval.tab4").info("[tab4] draw 1/2")
    assert capsys.readouterr() == ("", "[tab4] draw 1/2\n")
    with pytest.raises(ValueError, match="stdout"):
        setup_console("file")


def test_runlog_echoes_through_the_logger_and_keeps_its_file(console, tmp_path, capsys):
    from core.train.loop import RunLog

    setup_console()
    log = RunLog(tmp_path / "train.log")
    log("[vae/motion] epoch 1")
    assert capsys.readouterr().out == "[vae/motion] epoch 1\n"
    assert (tmp_path / "train.log").read_text() == "[vae/motion] epoch 1\n"
    quiet = []
    RunLog(tmp_path / "b.log", echo=quiet.append)("x")
    assert quiet == ["x"] and capsys.readouterr().out == ""
