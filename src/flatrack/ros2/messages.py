"""The ROS 2 messages the node speaks, as Cyclone DDS types, from their ``.msg`` definitions.

Each message is declared once, as the text of its ROS 2 ``.msg`` file (comments and constants
left out); from that text come both

- the Cyclone DDS type (:func:`message_type`): a ``cyclonedds.idl.IdlStruct`` dataclass named as
  ROS 2 names it on the wire (``geometry_msgs::msg::dds_::Twist_``), final and keyless, which
  Cyclone DDS serialises as plain CDR (XCDR1, little endian, 4-byte encapsulation header
  ``00 01 00 00``), the bytes ``rmw_cyclonedds_cpp`` reads and writes;
- the type description whose SHA-256 is the RIHS01 type hash (:mod:`flatrack.ros2.typehash`).

Mapping of the ``.msg`` types to the wire (ROS 2 design article "Interface definition using
.msg"): ``bool``, ``byte`` (octet), ``char`` (uint8), ``intN``/``uintN``, ``float32``/``float64``,
``string`` (``string<=N`` bounded), ``T[N]`` an array, ``T[]`` and ``T[<=N]`` sequences.

The definitions are those of ROS 2 Humble and Jazzy (common_interfaces, rcl_interfaces,
rmw_dds_common); they differ in one place, ``rmw_dds_common/Gid`` (``char[24]`` on Humble,
``char[16]`` from Iron on), so the messages are per distribution: :func:`message_type`
takes the distro.
"""

from __future__ import annotations

import dataclasses
import functools
import re
from dataclasses import dataclass

from flatrack.extras import require

__all__ = ["DEFINITIONS", "DISTROS", "FieldSpec", "fields_of", "dds_type_name", "message_type", "PRIMITIVES"]

DISTROS = ("humble", "jazzy")

_COMMON = {
    "builtin_interfaces/msg/Time": "int32 sec\nuint32 nanosec",
    "std_msgs/msg/Header": "builtin_interfaces/Time stamp\nstring frame_id",
    "geometry_msgs/msg/Vector3": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/msg/Point": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/msg/Quaternion": "float64 x\nfloat64 y\nfloat64 z\nfloat64 w",
    "geometry_msgs/msg/Pose": "Point position\nQuaternion orientation",
    "geometry_msgs/msg/PoseStamped": "std_msgs/Header header\nPose pose",
    "geometry_msgs/msg/PoseWithCovariance": "Pose pose\nfloat64[36] covariance",
    "geometry_msgs/msg/Twist": "Vector3 linear\nVector3 angular",
    "geometry_msgs/msg/TwistStamped": "std_msgs/Header header\nTwist twist",
    "geometry_msgs/msg/TwistWithCovariance": "Twist twist\nfloat64[36] covariance",
    "nav_msgs/msg/Odometry": ("std_msgs/Header header\nstring child_frame_id\n"
                              "geometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist"),
    "nav_msgs/msg/Path": "std_msgs/Header header\ngeometry_msgs/PoseStamped[] poses",
    "sensor_msgs/msg/Imu": ("std_msgs/Header header\ngeometry_msgs/Quaternion orientation\n"
                            "float64[9] orientation_covariance\ngeometry_msgs/Vector3 angular_velocity\n"
                            "float64[9] angular_velocity_covariance\ngeometry_msgs/Vector3 linear_acceleration\n"
                            "float64[9] linear_acceleration_covariance"),
    "sensor_msgs/msg/JointState": ("std_msgs/Header header\nstring[] name\nfloat64[] position\n"
                                   "float64[] velocity\nfloat64[] effort"),
    "diagnostic_msgs/msg/KeyValue": "string key\nstring value",
    "diagnostic_msgs/msg/DiagnosticStatus": ("byte level\nstring name\nstring message\nstring hardware_id\n"
                                             "KeyValue[] values"),
    "rmw_dds_common/msg/NodeEntitiesInfo": ("string<=256 node_namespace\nstring<=256 node_name\n"
                                            "Gid[] reader_gid_seq\nGid[] writer_gid_seq"),
    "rmw_dds_common/msg/ParticipantEntitiesInfo": "Gid gid\nNodeEntitiesInfo[] node_entities_info_seq",
}

#: Every message's ``.msg`` text by distro and full type name (``geometry_msgs/msg/Twist``).
DEFINITIONS: dict[str, dict[str, str]] = {
    "humble": {**_COMMON, "rmw_dds_common/msg/Gid": "char[24] data"},
    "jazzy": {**_COMMON, "rmw_dds_common/msg/Gid": "char[16] data"},
}

#: The ``.msg`` primitive types.
PRIMITIVES = ("bool", "byte", "char", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64",
              "float32", "float64", "string")

_FIELD = re.compile(r"^(?P<type>[A-Za-z_][A-Za-z0-9_/]*)(?P<bound><=\d+)?(?P<array>\[(?:<=)?\d*\])? "
                    r"(?P<name>[a-z][a-z0-9_]*)$")


@dataclass(frozen=True)
class FieldSpec:
    """One field of a ``.msg`` definition.

    Attributes
    ----------
    name : str
    base : str
        A primitive (:data:`PRIMITIVES`) or a full message name (``geometry_msgs/msg/Vector3``).
    string_bound : int
        Largest length of a bounded string (``string<=N``), 0 for none.
    array : {"", "array", "sequence"}
        ``T[N]``, ``T[]`` or ``T[<=N]``, or a single value.
    size : int
        The array's length or the sequence's bound (0: unbounded).
    """

    name: str
    base: str
    string_bound: int = 0
    array: str = ""
    size: int = 0


@functools.cache
def fields_of(type_name: str, distro: str) -> tuple[FieldSpec, ...]:
    """The fields of message ``type_name`` (``pkg/msg/Name``) on ``distro``, in order."""
    package = type_name.split("/")[0]
    specs = []
    for line in DEFINITIONS[distro][type_name].splitlines():
        match = _FIELD.match(line)
        if match is None:  # pragma: no cover (a declaration error)
            raise ValueError(f"{type_name}: cannot read the field {line!r}")
        base = match["type"]
        if base not in PRIMITIVES:
            pkg, _, name = base.rpartition("/")
            base = f"{pkg or package}/msg/{name}"
        bound = int(match["bound"][2:]) if match["bound"] else 0
        array, size = "", 0
        if match["array"]:
            inner = match["array"][1:-1]
            array = "sequence" if inner == "" or inner.startswith("<=") else "array"
            size = int(inner.lstrip("<=")) if inner.lstrip("<=") else 0
        specs.append(FieldSpec(match["name"], base, bound, array, size))
    return tuple(specs)


def dds_type_name(type_name: str) -> str:
    """The DDS type name ROS 2 gives message ``pkg/msg/Name``: ``pkg::msg::dds_::Name_``."""
    package, kind, name = type_name.split("/")
    return f"{package}::{kind}::dds_::{name}_"


def _wire_type(spec: FieldSpec, distro: str):
    types = require("cyclonedds.idl.types", feature="the ROS 2 node", extra="ros2")
    scalar = {"bool": bool, "byte": types.byte, "char": types.uint8, "string": str, "float32": types.float32,
              "float64": types.float64}
    if spec.base in scalar:
        base = scalar[spec.base]
    elif spec.base in PRIMITIVES:
        base = getattr(types, spec.base)
    else:
        base = message_type(spec.base, distro)
    if spec.string_bound:
        base = types.bounded_str[spec.string_bound]
    if spec.array == "array":
        return types.array[base, spec.size]
    if spec.array == "sequence":
        return types.sequence[base, spec.size] if spec.size else types.sequence[base]
    return base


def _default(spec: FieldSpec, distro: str) -> dataclasses.Field:
    if spec.array == "array":
        value = 0.0 if spec.base.startswith("float") else 0
        if spec.base in PRIMITIVES:
            return dataclasses.field(default_factory=lambda: [value] * spec.size)
        nested = message_type(spec.base, distro)
        return dataclasses.field(default_factory=lambda: [nested() for _ in range(spec.size)])
    if spec.array == "sequence":
        return dataclasses.field(default_factory=list)
    if spec.base == "string":
        return dataclasses.field(default="")
    if spec.base == "bool":
        return dataclasses.field(default=False)
    if spec.base.startswith("float"):
        return dataclasses.field(default=0.0)
    if spec.base in PRIMITIVES:
        return dataclasses.field(default=0)
    return dataclasses.field(default_factory=message_type(spec.base, distro))


def message_type(type_name: str, distro: str = "jazzy") -> type:
    """The Cyclone DDS type (an ``IdlStruct`` dataclass) of message ``type_name`` on ``distro``.

    Fields take the ``.msg`` defaults of zero (numbers), ``""`` and ``[]``; construct with
    keywords, e.g. ``message_type("geometry_msgs/msg/Vector3")(x=0.1)``. A quaternion's
    default is therefore all zeros (as rosidl's for a field without a default): set ``w``.

    Raises
    ------
    MissingExtraError
        Without Cyclone DDS (``pip install 'flatrack[ros2]'``).
    KeyError
        A type not declared in :data:`DEFINITIONS`.
    """
    if distro not in DEFINITIONS:
        raise KeyError(f"no ROS 2 distro {distro!r}: one of {', '.join(DISTROS)}")
    if type_name not in DEFINITIONS[distro]:
        raise KeyError(f"no message {type_name!r} is declared in flatrack.ros2.messages")
    return _message_type(type_name, distro)


@functools.cache
def _message_type(type_name: str, distro: str) -> type:
    """One class per (type, distro): a writer accepts only samples of its topic's own class."""
    idl = require("cyclonedds.idl", feature="the ROS 2 node", extra="ros2")
    class_name = type_name.split("/")[-1]
    bases = (idl.IdlStruct,)
    namespace = idl.IdlMeta.__prepare__(class_name, bases, typename=dds_type_name(type_name))
    for spec in fields_of(type_name, distro):
        namespace["__annotations__"][spec.name] = _wire_type(spec, distro)
        namespace[spec.name] = _default(spec, distro)
    cls = idl.IdlMeta(class_name, bases, namespace)
    cls.__qualname__ = f"{type_name}[{distro}]"
    return dataclasses.dataclass(cls)
