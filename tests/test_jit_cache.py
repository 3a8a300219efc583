"""pendid.jit_cache: the compile claim is exclusive, released on exit, and not waited for past its limit."""

from __future__ import annotations

import sys

import pytest

from pendid.jit_cache import CLAIM_SUFFIX, compile_claim

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="no flock")


def _held_elsewhere(target) -> bool:
    """Whether another holder has the claim now (a second descriptor cannot lock it without waiting)."""
    import fcntl
    import os

    fd = os.open(target.with_suffix(CLAIM_SUFFIX), os.O_CREAT | os.O_RDWR, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return False
    except BlockingIOError:
        return True
    finally:
        os.close(fd)


def test_the_claim_is_held_inside_the_block_and_released_after_it_even_on_an_error(tmp_path):
    target = tmp_path / "f-abc.so"
    with compile_claim(target):
        assert _held_elsewhere(target)
    assert not _held_elsewhere(target)
    with pytest.raises(RuntimeError):
        with compile_claim(target):
            raise RuntimeError("the compiler failed")
    assert not _held_elsewhere(target)


def test_a_claim_held_past_the_wait_is_not_waited_for(tmp_path):
    target = tmp_path / "f-abc.so"
    with compile_claim(target):  # another compile that does not end (here: this process's own, still open)
        entered = []
        with compile_claim(target, wait=0.2):
            entered.append(True)  # reached without the claim, to compile on its own
        assert entered

