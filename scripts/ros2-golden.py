#!/usr/bin/env python3
"""Golden CDR bytes and RIHS01 hashes of every ROS 2 message Sightline speaks, made by an
independent implementation: the `rosbags` package (its ROS 2 Jazzy type store).

    pip install rosbags==0.11.9 && python3 scripts/ros2-golden.py

writes crates/wire/tests/ros2-golden/: one `<package>__<Name>.cdr` per type (the payload with
its 4-byte encapsulation header), `<package>__<Name>.json` (the same message as JSON, field
names as in the .msg file), and `hashes.json` (type name -> RIHS01 hash). The Rust test
`crates/wire/tests/ros2_golden.rs` decodes each payload, compares it with the JSON, re-encodes
it and requires the same bytes, and compares its own hashes with these.

The values are chosen to exercise CDR alignment: odd-length strings before 4- and 8-byte
fields, empty and non-empty sequences, a nested sequence, a negative time.
"""
import json
import pathlib

import numpy as np
from rosbags.typesys import Stores, get_typestore

OUT = pathlib.Path(__file__).resolve().parent.parent / "crates/wire/tests/ros2-golden"

ts = get_typestore(Stores.ROS2_JAZZY)
T = ts.types

time = {"sec": -3, "nanosec": 999_999_999}
header = {"stamp": {"sec": 1_734_567_890, "nanosec": 123_456_789}, "frame_id": "wrist_camera_optical"}
odd_header = {"stamp": {"sec": 7, "nanosec": 1}, "frame_id": "w"}
point_a = {
    "positions": [0.1, -0.2, 0.3, 1.5707963267948966, -1e-12, 2.9, -2.9],
    "velocities": [0.0] * 7,
    "accelerations": [],
    "effort": [],
    "time_from_start": {"sec": 0, "nanosec": 12_500_000},
}
point_b = {
    "positions": [1.0],
    "velocities": [],
    "accelerations": [0.5],
    "effort": [3.25],
    "time_from_start": {"sec": 2, "nanosec": 0},
}
MESSAGES = {
    "builtin_interfaces/msg/Time": time,
    "builtin_interfaces/msg/Duration": {"sec": 5, "nanosec": 500},
    "std_msgs/msg/Header": header,
    "sensor_msgs/msg/Image": {
        "header": odd_header,
        "height": 2,
        "width": 3,
        "encoding": "16UC1",
        "is_bigendian": 0,
        "step": 6,
        "data": [0xE8, 0x03, 0x00, 0x00, 0xFF, 0xFF, 0x01, 0x00, 0x02, 0x00, 0x03, 0x00],
    },
    "sensor_msgs/msg/RegionOfInterest": {
        "x_offset": 1, "y_offset": 2, "height": 3, "width": 4, "do_rectify": True,
    },
    "sensor_msgs/msg/CameraInfo": {
        "header": odd_header,
        "height": 240,
        "width": 320,
        "distortion_model": "plumb_bob",
        "d": [0.1, -0.05, 0.001, 0.0, 0.0],
        "k": [277.1, 0.0, 159.5, 0.0, 277.1, 119.5, 0.0, 0.0, 1.0],
        "r": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        "p": [277.1, 0.0, 159.5, 0.0, 0.0, 277.1, 119.5, 0.0, 0.0, 0.0, 1.0, 0.0],
        "binning_x": 0,
        "binning_y": 0,
        "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False},
    },
    "sensor_msgs/msg/JointState": {
        "header": odd_header,
        "name": ["iiwa_joint_1", "iiwa_joint_2", "j3"],
        "position": [0.5, -1.25, 3.0],
        "velocity": [0.01, 0.0, -0.02],
        "effort": [],
    },
    "trajectory_msgs/msg/JointTrajectoryPoint": point_a,
    "trajectory_msgs/msg/JointTrajectory": {
        "header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": ""},
        "joint_names": ["a", "bb", "ccc", "dddd", "e", "f", "g"],
        "points": [point_a, point_b],
    },
    "geometry_msgs/msg/Point": {"x": 1.0, "y": -2.5, "z": 1e-300},
    "geometry_msgs/msg/Quaternion": {"x": 0.0, "y": 0.0, "z": 0.7071067811865476, "w": 0.7071067811865476},
    "geometry_msgs/msg/Pose": {
        "position": {"x": 0.5, "y": 0.0, "z": 1.2},
        "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
    },
    "geometry_msgs/msg/PoseStamped": {
        "header": {"stamp": {"sec": 12, "nanosec": 34}, "frame_id": "world"},
        "pose": {
            "position": {"x": 0.5, "y": -0.25, "z": 1.2},
            "orientation": {"x": 0.1, "y": 0.2, "z": 0.3, "w": 0.9273618495495703},
        },
    },
}


def build(typename, value):
    """The rosbags message object for a JSON-like value, by the type store's field list."""
    _, fields = ts.fielddefs[typename]
    args = {}
    for name, desc in fields:
        v = value[name]
        kind = desc[0]
        if kind == 2:  # NAME: nested message
            args[name] = build(desc[1], v)
        elif kind in (3, 4):  # ARRAY, SEQUENCE
            (sub_kind, sub), _ = desc[1]
            if sub_kind == 2:
                args[name] = [build(sub, x) for x in v]
            elif sub[0] == "string":
                args[name] = list(v)
            else:
                dtype = {"float64": np.float64, "uint8": np.uint8}[sub[0]]
                args[name] = np.array(v, dtype=dtype)
        else:
            args[name] = v
    return T[typename](**args)


def main():
    OUT.mkdir(parents=True, exist_ok=True)
    hashes = {}
    for typename, value in MESSAGES.items():
        stem = typename.replace("/msg/", "__")
        payload = ts.serialize_cdr(build(typename, value), typename)
        # Round trip through rosbags' own decoder, so the golden file is self-consistent.
        ts.deserialize_cdr(payload, typename)
        (OUT / f"{stem}.cdr").write_bytes(bytes(payload))
        (OUT / f"{stem}.json").write_text(json.dumps(value, indent=1) + "\n")
        hashes[typename] = ts.hash_rihs01(typename)
    (OUT / "hashes.json").write_text(json.dumps(hashes, indent=1, sort_keys=True) + "\n")
    print(f"wrote {len(MESSAGES)} messages and their hashes to {OUT}")


if __name__ == "__main__":
    main()
