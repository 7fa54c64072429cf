"""The fleet in the log as Foxglove's 3D panel reads it: /tf and /robot_description,
read back with the standard MCAP reader and its ROS 2 decoder (not rosbags)."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from hil.plant_side import RunOptions
from hil.run import run_scenario
from hil.scenarios import get_scenario


def test_a_runs_mcap_has_a_tf_tree_linking_every_body_to_the_world(tmp_path: Path) -> None:
    sc = get_scenario("plate-4-short")
    run_scenario(sc, RunOptions(seed=0, duration_s=1.5), tmp_path)
    mcap = next((tmp_path / "log").glob("*.mcap"))
    parent: dict[str, str] = {}
    poses: dict[str, list[tuple[float, float, float]]] = {}
    urdf = ""
    with mcap.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, _, msg in reader.iter_decoded_messages(
            topics=["/tf", "/robot_description"]
        ):
            if channel.topic == "/robot_description":
                urdf = msg.data
                continue
            for tr in msg.transforms:
                parent[tr.child_frame_id] = tr.header.frame_id
                t = tr.transform.translation
                poses.setdefault(tr.child_frame_id, []).append((t.x, t.y, t.z))
    bodies = ["payload"] + [
        f"v{i}/{link}"
        for i in range(4)
        for link in ("base_link", "arm_link1", "arm_link2", "end_effector")
    ]
    for body in bodies:
        frame, hops = body, 0
        while frame != "world":  # every body's chain ends at the world
            frame = parent[frame]
            hops += 1
            assert hops < 6, body
    assert parent["v2/end_effector"] == "v2/arm_link2"
    # the vehicles' bodies are where the layout put them, round the plate, and they move
    first = np.array([poses[f"v{i}/base_link"][0] for i in range(4)])
    assert np.allclose(np.linalg.norm(first[:, :2], axis=1), 0.77, atol=0.05)
    z = np.array(poses["v0/base_link"])[:, 2]
    assert z.max() - z.min() > 1e-4
    robot = ET.fromstring(urdf)
    links = {link.get("name") for link in robot.iter("link")}
    assert set(bodies) | {"world"} <= links
