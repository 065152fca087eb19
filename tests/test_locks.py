"""Folder locks: one writer per run or reproduction folder; a dead owner's lock is taken over."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

from covermove.errors import CovermoveError
from covermove.locks import LOCK_NAME, FolderLock

HOLD = """
import sys, time
from covermove.locks import FolderLock
FolderLock(sys.argv[1], "run").acquire()
print("held", flush=True)
time.sleep(60)
"""


def test_second_claim_is_refused_with_the_owner(tmp_path):
    with FolderLock(tmp_path / "run", "training run"):
        with pytest.raises(CovermoveError, match=r"in use by another covermove process \(pid \d+ on "):
            FolderLock(tmp_path / "run", "training run").acquire()
    FolderLock(tmp_path / "run").acquire().release()  # released: free again


def test_lock_of_a_killed_process_is_stale(tmp_path):
    folder = tmp_path / "run"
    owner = subprocess.Popen([sys.executable, "-c", HOLD, str(folder)], stdout=subprocess.PIPE, text=True)
    try:
        assert owner.stdout.readline().strip() == "held"
        with pytest.raises(CovermoveError, match=f"pid {owner.pid} "):
            FolderLock(folder).acquire()
    finally:
        owner.kill()
        owner.wait()
    deadline = time.monotonic() + 10
    while True:  # the kernel drops the lock with its owner
        try:
            lock = FolderLock(folder).acquire()
            break
        except CovermoveError:
            assert time.monotonic() < deadline
            time.sleep(0.05)
    assert (folder / LOCK_NAME).read_text().startswith(f"pid {os.getpid()} ")
    lock.release()
