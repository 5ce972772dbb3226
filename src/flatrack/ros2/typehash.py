"""RIHS01 type hashes of the node's messages (REP 2011, "Evolving Message Types"), from their ``.msg`` text.

ROS 2 from Iron on puts ``typehash=RIHS01_<64 hex>;`` in each endpoint's USER_DATA
(``rmw_cyclonedds_cpp``, ``create_readwrite_qos``), and tools such as ``ros2 topic info -v``
show it. The hash is the SHA-256 of the JSON text (Python's ``json.dumps`` defaults: ``", "`` and
``": "`` separators, keys in the order below) of::

    {"type_description": {"type_name": "pkg/msg/Name", "fields": [FIELD, ...]},
     "referenced_type_descriptions": [every nested type's description, sorted by type_name]}

with ``FIELD = {"name": ..., "type": {"type_id": ..., "capacity": ..., "string_capacity": ...,
"nested_type_name": ...}}``; ``type_id`` is the field type of ``type_description_interfaces/FieldType``
(:data:`FIELD_TYPE_IDS`) plus 48 for an array, 96 for a bounded and 144 for an unbounded sequence.
"""

from __future__ import annotations

import hashlib
import json

from flatrack.ros2.messages import DEFINITIONS, FieldSpec, fields_of

__all__ = ["FIELD_TYPE_IDS", "type_description", "type_hash", "user_data_entry"]

#: ``type_description_interfaces/FieldType`` ids of the ``.msg`` field types.
FIELD_TYPE_IDS = {"nested": 1, "int8": 2, "uint8": 3, "int16": 4, "uint16": 5, "int32": 6, "uint32": 7,
                  "int64": 8, "uint64": 9, "float32": 10, "float64": 11, "char": 13, "bool": 15, "byte": 16,
                  "string": 17, "bounded_string": 21}
_ARRAY, _BOUNDED_SEQUENCE, _SEQUENCE = 48, 96, 144


def _field(spec: FieldSpec) -> dict:
    nested = spec.base not in FIELD_TYPE_IDS
    if nested:
        base_id = FIELD_TYPE_IDS["nested"]
    elif spec.base == "string" and spec.string_bound:
        base_id = FIELD_TYPE_IDS["bounded_string"]
    else:
        base_id = FIELD_TYPE_IDS[spec.base]
    offset = {"": 0, "array": _ARRAY}.get(spec.array, _BOUNDED_SEQUENCE if spec.size else _SEQUENCE)
    return {"name": spec.name, "type": {"type_id": base_id + offset, "capacity": spec.size,
                                        "string_capacity": spec.string_bound,
                                        "nested_type_name": spec.base if nested else ""}}


def _describe(type_name: str, distro: str) -> dict:
    return {"type_name": type_name, "fields": [_field(spec) for spec in fields_of(type_name, distro)]}


def type_description(type_name: str, distro: str = "jazzy") -> dict:
    """The hashed form of message ``type_name``'s type description (see the module docstring)."""
    if type_name not in DEFINITIONS[distro]:
        raise KeyError(f"no message {type_name!r} is declared in flatrack.ros2.messages")
    referenced, todo = {}, [type_name]
    while todo:
        for spec in fields_of(todo.pop(), distro):
            if spec.base in DEFINITIONS[distro] and spec.base not in referenced:
                referenced[spec.base] = _describe(spec.base, distro)
                todo.append(spec.base)
    referenced.pop(type_name, None)
    return {"type_description": _describe(type_name, distro),
            "referenced_type_descriptions": [referenced[name] for name in sorted(referenced)]}


def type_hash(type_name: str, distro: str = "jazzy") -> str:
    """``RIHS01_<sha256 hex>`` of message ``type_name`` (``geometry_msgs/msg/Twist``) on ``distro``."""
    text = json.dumps(type_description(type_name, distro))
    return "RIHS01_" + hashlib.sha256(text.encode()).hexdigest()


def user_data_entry(type_name: str, distro: str) -> bytes:
    """What an endpoint of ``type_name`` carries in its USER_DATA: ``typehash=RIHS01_...;`` on Iron and
    later (Jazzy), nothing on Humble (its rmw sends none)."""
    if distro == "humble":
        return b""
    return f"typehash={type_hash(type_name, distro)};".encode()
