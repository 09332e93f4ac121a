"""Crash recovery: a process recording a trial is SIGKILLed; at the next start the trial is
marked interrupted and everything recorded up to a second before the kill is there."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from sqlalchemy import create_engine, func, select
from sqlalchemy.exc import OperationalError

from lumenforce.service.storage import TrialStore, open_database
from lumenforce.service.storage.models import ContactRecord, FrameRecord

CHILD = Path(__file__).with_name("crash_child.py")


def _wait_committed(url: str, trial_id: int, child: subprocess.Popen, more_than: int,
                    timeout_s: float = 60.0) -> None:
    """Poll the database until it holds more than `more_than` frames of the trial and then
    a newer commit (so a kill right after falls just after a commit)."""
    engine = create_engine(url)
    deadline = time.monotonic() + timeout_s
    seen = None
    try:
        while True:
            assert child.poll() is None, "the recording process ended on its own"
            assert time.monotonic() < deadline, f"no commit of {more_than} frames in time"
            try:
                with engine.connect() as connection:
                    count = connection.scalar(select(func.count()).select_from(FrameRecord)
                                              .where(FrameRecord.trial_id == trial_id))
            except OperationalError:  # the child is still creating the tables
                count = 0
            if count and count > more_than:
                if seen is not None and count > seen:
                    return
                seen = count
            time.sleep(0.01)  # polling with a deadline
    finally:
        engine.dispose()


def test_sigkill_mid_recording_loses_at_most_a_second(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'data' / 'lumenforce.sqlite'}"
    child = subprocess.Popen([sys.executable, str(CHILD), url], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    try:
        assert child.stdout is not None
        line = child.stdout.readline()
        assert line.strip().isdigit(), f"child did not start: {line!r} {child.stderr}"
        trial_id = int(line)
        # kill right after a commit was seen with more than 50 frames (polling the file)
        _wait_committed(url, trial_id, child, more_than=50)
        killed_at = time.time()
        os.kill(child.pid, signal.SIGKILL)
        assert child.wait(timeout=10) == -signal.SIGKILL
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
        for stream in (child.stdout, child.stderr):
            if stream is not None:
                stream.close()

    engine = open_database(url)  # the "restart": migrate, then mark interrupted trials
    try:
        store = TrialStore(engine)
        assert store.mark_interrupted() == [trial_id]
        info = store.get_trial(trial_id)
        assert info.status == "interrupted"
        with engine.connect() as connection:
            rows = connection.execute(select(FrameRecord.frame, FrameRecord.t_s)
                                      .where(FrameRecord.trial_id == trial_id)
                                      .order_by(FrameRecord.frame)).all()
            contacts = connection.scalar(select(func.count()).select_from(ContactRecord))
        frames = [r.frame for r in rows]
        assert frames == list(range(len(frames))), "a gap in the recorded frames"
        assert info.frames == len(frames) > 50
        assert rows[-1].t_s >= killed_at - 1.0, (
            f"last committed frame {killed_at - rows[-1].t_s:.2f} s before the kill")
        assert contacts == 2 * len(frames)  # a frame and its contacts commit together
        assert store.summary(trial_id)["frames"] == len(frames)
    finally:
        engine.dispose()
