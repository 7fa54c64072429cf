"""The logs' message types: standard ROS 2 types where one fits, the project's
own .msg definitions (package aerocarry_msgs) for the rest, all registered in
one rosbags typestore. The definitions are stored in every bag written."""

from __future__ import annotations

import shutil
from functools import cache
from pathlib import Path
from typing import Any

from rosbags.typesys import Stores, get_types_from_msg, get_typestore

POSE = "geometry_msgs/msg/PoseStamped"
TWIST = "geometry_msgs/msg/TwistStamped"
JOINTS = "sensor_msgs/msg/JointState"
FLOAT = "std_msgs/msg/Float64"
MASS = "aerocarry_msgs/msg/MassEstimate"
ENVELOPE = "aerocarry_msgs/msg/Envelope"
ROTORS = "aerocarry_msgs/msg/RotorSpeeds"
LINK = "aerocarry_msgs/msg/LinkStats"
MISSION = "aerocarry_msgs/msg/MissionState"
LOOP = "aerocarry_msgs/msg/LoopHealth"
TF = "tf2_msgs/msg/TFMessage"
STRING = "std_msgs/msg/String"

DEFINITIONS = {
    MASS: """
std_msgs/Header header
uint8 vehicle_id
float64 mass_kg          # the vehicle's m-hat, eq. (17)
bool consensus           # whether the vehicle ran the consensus term of eq. (18)
""",
    ENVELOPE: """
std_msgs/Header header
uint8 vehicle_id
float64 x_e_m            # end effector x in the body frame, measured (ground truth in HIL)
float64 z_e_m
float64 x_e_plan_m       # as planned by the groundstation
float64 z_e_plan_m
float64 x_limit_m        # x-bar_e from the consensus mass, eqs. (34)-(35)
float64 z_limit_m        # z-bar_e, propeller protection
float64 h_x              # activation of task 2, eq. (42), 0..1
float64 h_z              # activation of task 3
float64 consensus_mass_kg
""",
    ROTORS: """
std_msgs/Header header
uint8 vehicle_id
float64[] speed_rpm
""",
    LINK: """
std_msgs/Header header
string name
uint64 sent
uint64 delivered
uint64 lost
uint64 overflow
uint64 bytes_sent
float64 mean_latency_s
""",
    LOOP: """
std_msgs/Header header
uint8 vehicle_id
uint64 steps
uint64 deadline_misses
float64 period_error_p99_us  # |period - nominal| over the run so far
""",
    MISSION: """
std_msgs/Header header
uint8 phase              # AEROCARRY_PHASE
float64 mission_time_s   # since the grasped hover began (NaN before)
""",
}


@cache
def typestore() -> Any:
    """ROS 2 Humble's types plus aerocarry_msgs."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    types: dict[str, Any] = {}
    for name, text in DEFINITIONS.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


def header(ts: Any, t_ns: int, frame: str) -> Any:
    """A std_msgs/Header stamped t_ns."""
    Time = ts.types["builtin_interfaces/msg/Time"]
    stamp = Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)
    return ts.types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)


class BagWriter:
    """A rosbag2 (MCAP) writer over the typestore: put(topic, type, t_ns, msg)."""

    def __init__(self, path: Path) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer

        if path.exists():
            shutil.rmtree(path)
        self.ts = typestore()
        self._w = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._conns: dict[str, Any] = {}

    def __enter__(self) -> BagWriter:
        self._w.open()
        return self

    def __exit__(self, *_exc: object) -> None:
        self._w.close()

    def put(self, topic: str, msgtype: str, t_ns: int, msg: Any) -> None:
        c = self._conns.get(topic)
        if c is None:
            c = self._conns[topic] = self._w.add_connection(topic, msgtype, typestore=self.ts)
        self._w.write(c, t_ns, self.ts.serialize_cdr(msg, msgtype))
