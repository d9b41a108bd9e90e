"""Campaign telemetry as Parquet (``aeronav.write_telemetry``, the columns ``aeronav sil``
writes) read back with pyarrow."""

import numpy as np
import pyarrow.parquet as pq

import aeronav

EPISODE = {"preset": "train", "faults": ["blackout"], "max_steps": 240}


def test_py_022_parquet_telemetry_reads_back_with_pyarrow(tmp_path):
    path = tmp_path / "telemetry.parquet"
    cycles = aeronav.write_telemetry("mpc-fdir", 11, path, **EPISODE)
    table = pq.read_table(path)
    assert table.column_names == list(aeronav.TELEMETRY_COLUMNS)
    assert table.num_rows == cycles > 0
    # Typed columns: the seed unsigned 64-bit, floats single precision, flags booleans, and
    # the shadow command missing until a fault forks the shadow.
    schema = table.schema
    assert str(schema.field("seed").type) == "uint64"
    assert str(schema.field("cmd_fx").type) == "float"
    assert str(schema.field("latched").type) == "bool"
    assert schema.field("shadow_cmd_fx").nullable
    assert table.column("method").to_pylist() == ["mpc-fdir"] * cycles
    assert table.column("cycle").to_pylist() == list(range(cycles))
    # The commands are the Rust executive's, bit for bit.
    ref = aeronav.rust_fly("mpc-fdir", 11, **EPISODE)
    theirs = np.frombuffer(ref["commands"], dtype="<f4").reshape(-1, 6)
    axes = ["fx", "fy", "fz", "tx", "ty", "tz"]
    ours = np.stack([table.column(f"cmd_{a}").to_numpy() for a in axes], axis=1)
    assert ours.dtype == np.float32 and ours.tobytes() == theirs.tobytes()
    assert table.column("mode").to_pylist() == ref["modes"]
