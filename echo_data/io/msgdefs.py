"""ROS 2 message definitions (ros2msg text) of every type the MCAP import reads and the export writes.

MCAP files of the `ros2` profile carry each schema as its .msg text followed by the text of every type it uses,
each dependency introduced by a line of 80 '=' and `MSG: pkg/Name`, the way rosbag2 writes them. `definition(name)`
builds that text from the single-type texts below, so files written here open in Foxglove and ROS 2 tools.
"""
from __future__ import annotations

import re

EVENT_PACKET = "event_camera_msgs/msg/EventPacket"
LEGACY_EVENT_PACKET = "event_array_msgs/msg/EventArray"  # EventPacket's name before event_camera_msgs, same fields
DVS_EVENT_ARRAY = "dvs_msgs/msg/EventArray"
PROPHESEE_EVENT_ARRAY = "prophesee_event_msgs/msg/EventArray"
IMAGE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
JOINT_STATE = "sensor_msgs/msg/JointState"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
RAW_IMAGE = "foxglove_msgs/msg/RawImage"
LOG = "rcl_interfaces/msg/Log"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"

PACKET_TYPES = (EVENT_PACKET, LEGACY_EVENT_PACKET)
EVENT_TYPES = (EVENT_PACKET, LEGACY_EVENT_PACKET, DVS_EVENT_ARRAY, PROPHESEE_EVENT_ARRAY)
IMAGE_TYPES = (IMAGE, COMPRESSED_IMAGE)

_TIME = "int32 sec\nuint32 nanosec\n"
_HEADER = "builtin_interfaces/Time stamp\nstring frame_id\n"
_CD_EVENT = "uint16 x\nuint16 y\nbuiltin_interfaces/Time ts\nbool polarity\n"
_CD_EVENT_ARRAY = "std_msgs/Header header\nuint32 height\nuint32 width\n{pkg}/Event[] events\n"

_TEXTS = {
    "builtin_interfaces/msg/Time": _TIME,
    "std_msgs/msg/Header": _HEADER,
    EVENT_PACKET: (
        "std_msgs/Header header\n"
        "uint32 height\n"
        "uint32 width\n"
        "uint64 seq\n"
        "uint64 time_base\n"
        "string encoding\n"
        "bool is_bigendian\n"
        "uint8[] events\n"
    ),
    "dvs_msgs/msg/Event": _CD_EVENT,
    DVS_EVENT_ARRAY: _CD_EVENT_ARRAY.format(pkg="dvs_msgs"),
    "prophesee_event_msgs/msg/Event": _CD_EVENT,
    PROPHESEE_EVENT_ARRAY: _CD_EVENT_ARRAY.format(pkg="prophesee_event_msgs"),
    IMAGE: (
        "std_msgs/Header header\n"
        "uint32 height\n"
        "uint32 width\n"
        "string encoding\n"
        "uint8 is_bigendian\n"
        "uint32 step\n"
        "uint8[] data\n"
    ),
    COMPRESSED_IMAGE: "std_msgs/Header header\nstring format\nuint8[] data\n",
    JOINT_STATE: "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n",
    "geometry_msgs/msg/Point": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/msg/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
    "geometry_msgs/msg/Pose": "Point position\nQuaternion orientation\n",
    POSE_STAMPED: "std_msgs/Header header\nPose pose\n",
    "geometry_msgs/msg/Vector3": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/msg/Transform": "Vector3 translation\nQuaternion rotation\n",
    "geometry_msgs/msg/TransformStamped": "std_msgs/Header header\nstring child_frame_id\nTransform transform\n",
    TF_MESSAGE: "geometry_msgs/TransformStamped[] transforms\n",
    "sensor_msgs/msg/RegionOfInterest": "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n",
    CAMERA_INFO: (
        "std_msgs/Header header\n"
        "uint32 height\n"
        "uint32 width\n"
        "string distortion_model\n"
        "float64[] d\n"
        "float64[9] k\n"
        "float64[9] r\n"
        "float64[12] p\n"
        "uint32 binning_x\n"
        "uint32 binning_y\n"
        "RegionOfInterest roi\n"
    ),
    RAW_IMAGE: (
        "builtin_interfaces/Time timestamp\n"
        "string frame_id\n"
        "uint32 width\n"
        "uint32 height\n"
        "string encoding\n"
        "uint32 step\n"
        "uint8[] data\n"
    ),
    LOG: (
        "byte DEBUG=10\n"
        "byte INFO=20\n"
        "byte WARN=30\n"
        "byte ERROR=40\n"
        "byte FATAL=50\n"
        "builtin_interfaces/Time stamp\n"
        "uint8 level\n"
        "string name\n"
        "string msg\n"
        "string file\n"
        "string function\n"
        "uint32 line\n"
    ),
}

_TEXTS[LEGACY_EVENT_PACKET] = _TEXTS[EVENT_PACKET]

_PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32", "uint32",
               "int64", "uint64", "string", "wstring"}
_SEPARATOR = "=" * 80


def _dependencies(name: str) -> list[str]:
    """Full names of the message types the fields of `name` use, in field order (relative names resolved)."""
    pkg = name.split("/")[0]
    deps = []
    for line in _TEXTS[name].splitlines():
        base = re.sub(r"\[.*\]$", "", line.split()[0])
        if "=" in line or base in _PRIMITIVES:
            continue
        dep_pkg, _, dep_name = base.rpartition("/")
        deps.append(f"{dep_pkg or pkg}/msg/{dep_name}")
    return deps


def definition(name: str) -> str:
    """The ros2msg schema text of type `name` ('pkg/msg/Name'): its fields, then each dependency once."""
    order: list[str] = []

    def visit(n: str) -> None:
        for dep in _dependencies(n):
            if dep not in order:
                order.append(dep)
                visit(dep)

    visit(name)
    parts = [_TEXTS[name]]
    for dep in order:
        pkg, _, short = dep.split("/")
        parts.append(f"{_SEPARATOR}\nMSG: {pkg}/{short}\n{_TEXTS[dep]}")
    return "".join(parts)
