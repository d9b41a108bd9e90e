"""TRN-079: the training log's TensorBoard event file opens with TensorBoard's own reader.

The fixture under tests/data/training-log is what the Rust writer (`train::tensorboard`, called by
`report::write_log`) produces for the rows of `train/tests/tensorboard.rs`, which checks it byte
for byte; here TensorBoard reads it and its scalars must be the CSV's columns.
"""

import csv
import math
from pathlib import Path

import numpy as np
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

DATA = Path(__file__).parent / "data" / "training-log"


def test_trn_079_tensorboard_reads_the_training_log_events():
    acc = EventAccumulator(str(DATA / "tensorboard" / "ta-ppo-seed1"))
    acc.Reload()
    with open(DATA / "ta-ppo-seed1.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    columns = [c for c in rows[0] if c != "timesteps"]
    # A column that is NaN in every row (no finished episode, no gradient split) has no events.
    present = [c for c in columns if any(not math.isnan(float(r[c])) for r in rows)]
    assert set(acc.Tags()["scalars"]) == {f"ppo/{c}" for c in present}
    assert len(present) < len(columns), "the fixture holds an all-NaN column"
    for c in present:
        events = acc.Scalars(f"ppo/{c}")
        want = [(int(r["timesteps"]), np.float32(r[c])) for r in rows if not math.isnan(float(r[c]))]
        assert [e.step for e in events] == [s for s, _ in want], c
        assert [np.float32(e.value) for e in events] == [v for _, v in want], c
    # wall_time is the run's own clock: the rows' rollout + update seconds summed.
    clock = np.cumsum([float(r["rollout_s"]) + float(r["update_s"]) for r in rows])
    got = [e.wall_time for e in acc.Scalars("ppo/entropy")]
    assert np.allclose(got, clock, rtol=0, atol=1e-6)
