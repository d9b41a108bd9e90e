"""The episode replay (``aeronav.write_replay``, docs/replay.md) read back with the ``mcap``
package, MCAP's own Python reader."""

import json

import pytest
from mcap.reader import make_reader

import aeronav

TOPICS = {
    "/tf": "foxglove.FrameTransforms",
    "/scene": "foxglove.SceneUpdate",
    "/vehicle": "foxglove.SceneUpdate",
    "/lidar": "foxglove.PointCloud",
    "/camera/rgb": "foxglove.CompressedImage",
    "/camera/depth": "foxglove.RawImage",
    "/events": "foxglove.Log",
    "/gnc": "aeronav.Gnc",
    "/mode": "aeronav.Mode",
    "/fdir": "aeronav.Fdir",
}


def test_py_021_replay_reads_back_with_the_mcap_reader(tmp_path):
    path = tmp_path / "ta-ppo.mcap"
    written = aeronav.write_replay("ta-ppo", 500_001, path, max_steps=60, faults=["blackout"])
    assert written["cycles"] == 60 and path.stat().st_size == written["bytes"]
    counts, schemas, messages = {}, {}, {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert {c.topic for c in summary.channels.values()} == set(TOPICS)
        for schema, channel, message in reader.iter_messages():
            schemas[channel.topic] = schema.name
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            messages.setdefault(channel.topic, json.loads(message.data))
        f.seek(0)
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert schemas == TOPICS
    assert sum(counts.values()) == written["messages"]
    for topic in ("/vehicle", "/gnc", "/mode", "/fdir"):
        assert counts[topic] == 60, topic
    assert counts["/tf"] == 61  # the reset, then every cycle
    assert meta["aeronav.episode"]["method"] == "ta-ppo"
    assert meta["aeronav.episode"]["outcome"] == written["outcome"]
    # The learned detector's per-channel thresholds travel with the scores.
    fdir = messages["/fdir"]
    assert set(fdir["channels"]) == {"lidar", "rgbd", "imu", "radiation"}
    assert all(ch["tau"] > 0 for ch in fdir["channels"].values())
    cloud = messages["/lidar"]
    assert cloud["frame_id"] == "vehicle" and cloud["point_stride"] == 12


def test_py_021_replay_errors_are_python_exceptions(tmp_path):
    with pytest.raises(aeronav.InvalidConfigError, match="unknown method"):
        aeronav.write_replay("no-such-method", 1, tmp_path / "x.mcap")
    with pytest.raises(aeronav.AeroNavError, match="aeronav train"):
        aeronav.write_replay("ta-ppo", 1, tmp_path / "x.mcap", weights_dir=tmp_path)
    assert list(tmp_path.iterdir()) == []
