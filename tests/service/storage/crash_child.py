"""Child process of test_crash_recovery: records frames (t_s = wall clock) into a trial until
it is killed. Prints the trial id once recording runs."""

from __future__ import annotations

import sys
import time

from lumenforce.service.storage import Recorder, TrialStore, open_database


def main(url: str) -> None:
    engine = open_database(url)
    store = TrialStore(engine)
    trial = store.create_trial("RCCA", operator="crash test")
    store.start_trial(trial.id)
    recorder = Recorder(engine, flush_s=0.5)
    print(trial.id, flush=True)
    frame = 0
    while True:
        t = time.time()
        recorder.add_frame(trial.id, {"frame": frame, "t_s": t, "status": "ok",
                                      "max_f_N": 0.001 * frame},
                           [{"contact_id": k, "f_N": 0.001 * frame} for k in range(2)])
        recorder.add_resultant(trial.id, {"t_s": t, "fx_N": 0.1, "fy_N": 0.0, "fz_N": 0.0})
        frame += 1
        time.sleep(1 / 100)  # the recording's 100 Hz source


if __name__ == "__main__":
    main(sys.argv[1])
